"""The ROS nodes of the loop process: the same names, parameters, services, topics and /diagnostics
as the separate-process graph, with the critical path taken out of their callbacks.

Each node is a thin adapter around the loop (`pam_loop.process.LoopProcess`): the plant, the
regulator, the reference and every controller keep their node (`/pam/plant_sim`, `/pam/regulator`,
`/pam/reference`, `/pam/<controller>`), publish their topics from the loop's publishing thread, and
serve their services and parameters on the executor thread. What they exchange with each other in
the separate graph (state, reference, setpoints, applied pressures) is a direct call inside the
loop; their start-up barriers therefore wait only for the readers outside the process (recorder,
live view). Operator input (select_controller, emergency_stop, the regulator's services) goes to
the loop as a queued command, applied at the start of its next tick, never run on the loop thread
by a callback.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from pam_control import regulator_services as services
from pam_control.controller_node import ROLE as CONTROLLER_ROLE
from pam_control.controller_node import ControllerNode
from pam_interfaces import topics
from pam_ros.barrier import GraphBarrier
from pam_ros.diagnostics import Diagnostics
from pam_ros.endpoints import message_class, role_endpoints, wall_timer
from pam_ros.logs import ThrottledLog
from pam_ros.params import freeze_parameters, node_kwargs
from pam_ros.qos import qos

if TYPE_CHECKING:
    from pam_loop.cycle import ControllerSlot, LoopCycle
    from pam_loop.process import LoopProcess

PUBLISHER_CHECK_PERIOD_S = 0.2  # wall; who publishes pressure/applied (a graph query on the executor thread)
COMMAND_WAIT_S = 0.5  # a service waits this long for the loop to apply its command
SELECT_QUEUE_DEPTH = 10  # select_controller requests kept while the executor is behind


def _ignore(*_: Any) -> None:
    """The callback of a topic the loop gets by a direct call: no subscription is made for it."""


class LoopPlantNode(Node):
    """`plant_sim` / `plant_daq`: state, pressure/measured and /clock of each tick; the loop's start."""

    def __init__(self, name: str, loop: LoopProcess) -> None:
        super().__init__(name, **node_kwargs())
        freeze_parameters(self, serve=False)  # served by pam_loop.param_host
        self.loop = loop
        loop.build(self)
        ns = loop.rig.namespace
        self.endpoints = role_endpoints(
            self, "plant", ns, {topics.APPLIED: _ignore}, lockstep=False, direct=(topics.APPLIED,)
        )
        self.state_pub = self.endpoints.publishers[topics.STATE]
        self.measured_pub = self.endpoints.publishers[topics.MEASURED]
        self.clock_pub = self.endpoints.publishers[topics.CLOCK]
        self.diagnostics = Diagnostics(self, "plant_sim")
        self.barrier = GraphBarrier(self, "plant", ns, lockstep=False, on_ready=loop.start, direct=loop.roles)
        self.barrier.watch(self.endpoints)
        self.applied_topic = topics.resolve(ns, topics.APPLIED)
        self.regulator_name = f"{ns.rstrip('/')}/regulator"
        self.publisher_timer = wall_timer(self, PUBLISHER_CHECK_PERIOD_S, self.check_applied_publishers)

    @property
    def exit_code(self) -> int:
        """The process's exit code as `pam_ros.runner` reads it from its nodes (3: a fault, outputs safe)."""
        return self.loop.exit_code

    def check_applied_publishers(self) -> None:
        """Only this process's regulator may publish pressure/applied: a second publisher cannot move the
        plant (it listens to nobody), but its messages would stand in the record beside the run's, so it
        ends the run safe, exit 3, as in the separate graph."""
        if self.loop.done:
            return
        names = [
            f"{e.node_namespace.rstrip('/')}/{e.node_name}"
            for e in self.get_publishers_info_by_topic(self.applied_topic)
        ]
        # the loop's regulator is its one publisher: a second, whatever its name (a stray may take the
        # regulator's), would stand in the record beside it
        if len(names) > 1:
            self.loop.fault(
                f"pressure/applied has publishers {sorted(names)}; only this loop's {self.regulator_name} may"
            )


class LoopReferenceNode(Node):
    """`reference`: the scenario's reference of each tick, on `reference`."""

    def __init__(self, loop: LoopProcess) -> None:
        super().__init__("reference", **node_kwargs())
        freeze_parameters(self, serve=False)
        ns = loop.rig.namespace
        self.endpoints = role_endpoints(
            self, "reference", ns, {topics.STATE: _ignore}, lockstep=False, direct=(topics.STATE,)
        )
        self.pub = self.endpoints.publishers[topics.REFERENCE]
        self.barrier = GraphBarrier(self, "reference", ns, lockstep=False, direct=loop.roles)
        self.barrier.watch(self.endpoints)


class LoopRegulatorNode(Node):
    """`regulator`: pressure/applied and active_controller of the loop; the operator's way in.

    select_controller, emergency_stop (topic) and the `regulator/emergency_stop` and `regulator/reset`
    services act on the loop's regulator and selector as commands of its next tick; the services
    answer once the loop has applied them (so "safe" means written to the plant)."""

    def __init__(self, loop: LoopProcess) -> None:
        super().__init__("regulator", **node_kwargs())
        freeze_parameters(self, serve=False)
        self.loop = loop
        self.throttled = ThrottledLog(self.get_logger())
        ns = loop.rig.namespace
        callbacks: dict[str, Callable[..., None]] = {
            topics.SETPOINT: _ignore,
            topics.SELECT_CONTROLLER: self.on_select,
            topics.EMERGENCY_STOP: self.on_emergency_stop,
        }
        self.endpoints = role_endpoints(
            self, "regulator", ns, callbacks, lockstep=False, direct=(topics.SETPOINT, topics.SELECT_CONTROLLER)
        )
        # select_controller on the executor (its callbacks capped a second, `pam_loop.process`), a shallow
        # queue: a stray's flood of requests waits in the middleware instead of taking the loop's GIL;
        # emergency_stop stays on the uncapped data loop, never queued behind them
        self.select_sub = self.create_subscription(
            String, topics.resolve(ns, topics.SELECT_CONTROLLER), self.on_select, SELECT_QUEUE_DEPTH
        )
        self.applied_pub = self.endpoints.publishers[topics.APPLIED]
        self.active_pub = self.endpoints.publishers[topics.ACTIVE_CONTROLLER]
        self.estop_sub = self.endpoints.subscriptions[topics.EMERGENCY_STOP]
        self.reset_srv = self.create_service(Trigger, topics.resolve(ns, topics.RESET_SERVICE), self.on_reset)
        self.estop_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.EMERGENCY_STOP_SERVICE), self.on_emergency_stop_service
        )
        self.release_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.RELEASE_STOP_SERVICE), self.on_release_stop
        )
        self.diagnostics = Diagnostics(self, "regulator")
        self.barrier = GraphBarrier(self, "regulator", ns, lockstep=False, direct=loop.roles)
        self.barrier.watch(self.endpoints)
        self.holds = services.StopHolds()
        self.refused_requests = 0
        self.active_pub.publish(String(data=loop.cycle.selector.active))

    def _apply(self, action: Callable[[LoopCycle, float], str]) -> str | None:
        """Run `action` on the loop's next tick; its answer, or None if the loop did not get to it in time."""
        done = threading.Event()
        answer: list[str] = []

        def command(cycle: LoopCycle, t_s: float) -> None:
            answer.append(action(cycle, t_s))
            done.set()

        if not self.loop.running:  # before the first tick or after the last: nothing else touches them
            command(self.loop.cycle, self.loop.cycle_time_s())
            return answer[0]
        self.loop.cycle.command(command)
        return answer[0] if done.wait(COMMAND_WAIT_S) else None

    def _stop(self, reason: str) -> threading.Event:
        """The emergency stop, ahead of every other command (`LoopCycle.request_stop`); set once written."""
        if self.loop.running:
            return self.loop.cycle.request_stop(reason)
        self.loop.cycle.emergency_stop(self.loop.cycle_time_s(), reason)  # no tick runs: nothing else touches it
        written = threading.Event()
        written.set()
        return written

    def on_select(self, msg: String) -> None:
        def select(cycle: LoopCycle, t_s: float) -> None:
            try:
                when, name = cycle.selector.request(msg.data, t_s)
            except ValueError as err:
                self.refused_requests += 1
                self.throttled.error("select", f"ignored select_controller: {err}")
                return
            self.throttled.info("switch", f"switch requested: {name} at t={when:.3f} s")

        self.loop.cycle.command(select)

    def on_emergency_stop(self, msg: Bool) -> None:
        action = self.holds.on_topic(bool(msg.data))
        if action == "stop":
            self._stop("emergency stop (emergency_stop topic)")
            self.throttled.error(
                "emergency_stop topic", "EMERGENCY STOP via emergency_stop topic: safe pressure, latched"
            )
        elif action == "released":
            self.throttled.warning("released", "emergency_stop released; regulator/reset may now clear the stop")

    def on_emergency_stop_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Stop; answered once the loop has written the safe pressure to the plant."""
        self.throttled.error("emergency_stop service", "EMERGENCY STOP via regulator/emergency_stop service")
        self.holds.on_service_stop()
        written = self._stop("emergency stop (regulator/emergency_stop service)").wait(COMMAND_WAIT_S)
        answer = (
            services.stop_answer(self.loop.cycle.regulator.applied.tolist(), "written to the plant by the loop")
            if written
            else services.unconfirmed("stop", COMMAND_WAIT_S)
        )
        return services.respond(response, answer)

    def on_release_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Release a service stop, so that `regulator/reset` may clear it (a bare reset leaves it in force)."""
        answer = self.holds.release()
        self.throttled.warning("release_stop", f"regulator/release_stop: {answer.message}")
        return services.respond(response, answer)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Clear a latched stop on the loop's next tick once no stop is held."""
        who = services.node_names(self.get_publishers_info_by_topic(self.estop_sub.topic_name))
        answer = self.holds.refuse_reset(who, self.loop.cycle.regulator.latched_summary()) or self._reset(who)
        self.throttled.warning("reset", f"regulator reset ({answer.message})")
        return services.respond(response, answer)

    def _reset(self, who: str) -> services.Answer:
        """The reset as a command of the loop's next tick; what it cleared, or that the loop did not confirm it."""

        def reset(cycle: LoopCycle, t_s: float) -> str:
            return cycle.regulator.reset(t_s) or ""

        cleared = self._apply(reset)
        return services.unconfirmed("reset", COMMAND_WAIT_S) if cleared is None else services.reset_answer(cleared, who)


class LoopControllerNode(ControllerNode):
    """A controller of the loop: the lifecycle node of the separate graph, its law run by the loop.

    Configure builds the law (as `ControllerNode` does) and the setpoint publisher; activate hands the
    law to its slot of the loop (bumpless from the next tick); deactivate takes it out (the selector's
    fallback or the regulator's watchdog takes the ticks); cleanup drops it."""

    serve_parameters = False  # served by pam_loop.param_host

    def __init__(self, name: str, slot: ControllerSlot, loop: LoopProcess) -> None:
        self.slot = slot
        self.loop = loop
        super().__init__(name)

    @property
    def message_info_later(self) -> list[str]:
        return []  # no subscriptions: the loop feeds the law

    def create_endpoints(self, namespace: str, lockstep: bool) -> None:
        entry = topics.spec(topics.SETPOINT)
        self.setpoint_pub = self.create_lifecycle_publisher(
            message_class(entry.msg_type), topics.resolve(namespace, entry.name), qos(entry.qos)
        )
        self.diagnostics = Diagnostics(self, self.controller_name)
        self.barrier = GraphBarrier(self, CONTROLLER_ROLE, namespace, lockstep=False, direct=self.loop.roles)
        self.barrier.watch_publisher(topics.SETPOINT, self.setpoint_pub)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        if result == TransitionCallbackReturn.SUCCESS and self.law is not None:
            self.slot.activate(self.law)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.slot.deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.slot.deactivate()
        self.slot.law = None
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.slot.deactivate()
        return super().on_shutdown(state)
