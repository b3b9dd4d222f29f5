"""`regulator`: the pressure-regulator driver node, backend `sim`, with the controller selector.

Takes pressure/setpoint, lets through only the active controller's (`pam_control.selector`),
applies `pam_control.regulator.PressureRegulator` (stamps judged on the regulator's own clock,
NaN/inf rejected, clamp, slew, watchdog) and publishes pressure/applied with the setpoint's stamp
and source; the simulated plant consumes it (its model holds the regulator's lag).

When a setpoint is judged and which applied pressure goes out is the timing protocol,
`pam_control.lockstep`; this node turns messages into plain values for it and publishes what it
decides. In lockstep the own clock is the tick being served (the latest `state` of the plant),
every tick gets exactly one applied pressure (a missed tick is closed as `held`, a setpoint after
its tick's close is judged but not published: `late_not_published`) and /diagnostics come every
`control_rate_hz` states. In realtime the own clock is the wall time at which a setpoint arrives;
the regulator has no `state` subscription (`topics.GRAPH`: one delivery fewer per period), its
watchdog checks on a wall timer every half period and /diagnostics come on a 1 s wall timer.

The clock is the plant's: only the plant's states count (`pam_ros.provenance`: the node of the
plant's name, else the first sender); another sender's, a stray node's or a replayed bag's, are
ignored and counted (`foreign_states`), since one forged state would close the plant's current
tick as `held`, which the plant takes as its command.

Long because: one node serves both timing modes, its three operator services and its diagnostics;
the decisions themselves live in `pam_control.lockstep` and `pam_control.regulator_services`.

Emergency stop: `emergency_stop` (std_msgs/Bool; `true` held until `false`) or the
`regulator/emergency_stop` service (std_srvs/Trigger, answered once the safe pressure is
published and acknowledged). `regulator/reset` clears it only once the stop has been released
(`pam_control.regulator_services`: a bare reset leaves a service stop in force) and says what it
cleared and who publishes on `emergency_stop`. Parameters are read-only for the run (`pam_ros.params`).

Senders: each controller name (`header.frame_id`) is bound to the publisher that first used it
(`pam_control.senders`); a second live publisher claiming the same name latches the safe pressure
and names both nodes (a spoofer with stamps just ahead of the own clock would otherwise drive the
rig and lock the real controller out). Reset forgets the bindings.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.subscription import MessageInfo
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from pam_control import regulator_services as services
from pam_control.lockstep import Applied, Event, Late, Lockstep, Realtime, Refused, Switched, protocol
from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_control.senders import SenderBinding
from pam_interfaces import messages, topics
from pam_interfaces.rig import rig_section
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.diagnostics import Diagnostics, latency_summary
from pam_ros.endpoints import role_endpoints, wall_timer
from pam_ros.logs import ThrottledLog
from pam_ros.params import node_kwargs, node_parameters, parameter, parameter_service
from pam_ros.provenance import RunPublisher
from pam_ros.runner import NodeSpec, run_nodes

NS_PER_S = messages.NS_PER_S
LATENCY_SAMPLES_MAX = 100_000  # per diagnostics report; a flood of setpoints cannot grow memory
REALTIME_CHECKS_PER_PERIOD = 2
ESTOP_ACK_TIMEOUT_S = 0.2  # blocks the node (latched safe anyway); acks come with DDS heartbeats
DIAGNOSTICS_PERIOD_S = 1.0  # wall; realtime /diagnostics (lockstep: every control_rate_hz ticks, 1 s of sim time)


class RegulatorNode(Node):
    """Adapts the regulator core and its timing protocol to the setpoint/applied topics and the plant tick."""

    def __init__(self, *, plant_direct: bool = False) -> None:
        """`plant_direct`: the plant node of this process (`pam_sim.rig_side_node`) takes each applied
        pressure by a direct call (`applied_listener`), not over DDS: the barrier waits for no plant
        reader of `pressure/applied`."""
        super().__init__("regulator", **node_kwargs())
        self.throttled = ThrottledLog(self.get_logger())  # per-message lines: cheap when suppressed
        self.rig = rig_section(node_parameters(self))
        self.lockstep = self.rig.timing.lockstep
        self.regulator, self.selector = self._make_core()
        self.protocol: Lockstep | Realtime = protocol(
            self.lockstep, self.regulator, self.selector, self.rig.timing.period_s
        )
        self.foreign = 0  # setpoints whose frame_id is no controller of this run
        self.refused_requests = 0
        self.malformed = 0
        self.ticks = 0  # lockstep: states of the plant served
        self.holds = services.StopHolds()
        self.senders = SenderBinding()
        self._conflicting: set[bytes] = set()  # publishers found claiming a bound name (until reset)
        self._latency_ms: list[float] = []
        self.applied_listener: Callable[[JointState], None] | None = None  # the fused plant's input
        self._make_endpoints(plant_direct)
        self._make_services()
        self.active_pub.publish(String(data=self.selector.active))
        if not self.lockstep:
            self._start_wall_timers()
        # every parameter read-only, undeclared names refused, requests bounded (pam_ros.params): counted there
        self.parameter_service = parameter_service(self)

    def _make_core(self) -> tuple[PressureRegulator, Selector]:
        """The regulator core and the selector, from the rig and the `selector.*` parameters."""
        period = self.rig.timing.period_s
        # realtime: the watchdog checks every half period, so a command may come up to half a period late
        # without a trip and the safe pressure still comes within stale_periods + 1 periods
        self.watch_period_s = period / (1 if self.lockstep else REALTIME_CHECKS_PER_PERIOD)
        regulator = PressureRegulator(
            self.rig.limits, self.rig.watchdog, len(self.rig.chambers), period, check_period_s=self.watch_period_s
        )
        schedule = [str(r) for r in parameter(self, "selector.schedule", [""]) if r]
        standby = [str(n) for n in parameter(self, "selector.standby", [""]) if n]
        selector = Selector(
            active=str(parameter(self, "selector.active", self.rig.defaults.controller)),
            fallback=str(parameter(self, "selector.fallback", "")),
            stale_after_s=self.rig.watchdog.stale_periods * period,
            known=frozenset({*standby, *(r.partition("@")[0].strip() for r in schedule)}),
        )
        for request in schedule:
            selector.request(request, 0.0)
        return regulator, selector

    def _make_endpoints(self, plant_direct: bool) -> None:
        """Topics (`topics.GRAPH`: state in lockstep only), the clock source and the start-up barrier."""
        ns = self.rig.namespace
        callbacks: dict[str, Callable[..., None]] = {topics.SETPOINT: self.on_setpoint}
        if self.lockstep:  # the clock; realtime: the wall clock, no state subscription
            callbacks[topics.STATE] = self.on_tick
        callbacks |= {topics.SELECT_CONTROLLER: self.on_select, topics.EMERGENCY_STOP: self.on_emergency_stop}
        self.endpoints = role_endpoints(self, "regulator", ns, callbacks, lockstep=self.lockstep)
        self.applied_pub = self.endpoints.publishers[topics.APPLIED]
        self.active_pub = self.endpoints.publishers[topics.ACTIVE_CONTROLLER]
        self.setpoint_sub = self.endpoints.subscriptions[topics.SETPOINT]
        self.estop_sub = self.endpoints.subscriptions[topics.EMERGENCY_STOP]
        self.state_topic = topics.resolve(ns, topics.STATE)
        # lockstep: the one publisher whose states count (the plant: pam_ros.provenance), the clock
        self.clock_source = (
            RunPublisher(self, self.state_topic, topics.STATE, ns, "ignored: the regulator's clock is the plant's")
            if self.lockstep
            else None
        )
        self.diagnostics = Diagnostics(self, "regulator")
        self.barrier = GraphBarrier(
            self,
            "regulator",
            ns,
            lockstep=self.lockstep,
            direct=("plant",) if plant_direct else (),
            # the plant, before its first tick
            on_ready=self.clock_source.graph_started if self.clock_source is not None else None,
        )
        self.barrier.watch(self.endpoints)

    def _make_services(self) -> None:
        """regulator/reset, regulator/emergency_stop and regulator/release_stop (std_srvs/Trigger)."""
        ns = self.rig.namespace
        self.reset_srv = self.create_service(Trigger, topics.resolve(ns, topics.RESET_SERVICE), self.on_reset)
        self.estop_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.EMERGENCY_STOP_SERVICE), self.on_emergency_stop_service
        )
        self.release_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.RELEASE_STOP_SERVICE), self.on_release_stop
        )

    def _start_wall_timers(self) -> None:
        """Realtime: the watchdog every half period and /diagnostics once a second, on the data loop
        (serialized with the setpoints, whose latency samples the diagnostics summarise)."""
        wall_timer(self, self.watch_period_s, self.on_wall_tick, data=True)
        wall_timer(self, DIAGNOSTICS_PERIOD_S, self.on_wall_diagnostics, data=True)

    def own_now_s(self) -> float:
        """The regulator's clock: the tick it serves (lockstep), the wall time now (realtime)."""
        return self.protocol.now_s()

    def on_setpoint(self, msg: JointState, info: MessageInfo | None) -> None:
        """A setpoint: parsed, its name and sender checked, then fed to the protocol."""
        now = self.own_now_s()
        t_ns = messages.stamp_ns(msg.header.stamp)
        if not self.lockstep and len(self._latency_ms) < LATENCY_SAMPLES_MAX:
            self._latency_ms.append(now * 1e3 - t_ns / 1e6)  # the state's sample time to this arrival
        try:
            setpoint = messages.pressures_of(msg, self.rig.chambers)
        except ValueError as err:
            self.malformed += 1
            self.throttled.error("malformed", f"rejected pressure/setpoint: {err}")
            return
        name = msg.header.frame_id
        if name not in self.selector.known:
            self.foreign += 1
            self.throttled.error(
                "foreign", f"ignored pressure/setpoint from {name[:64]!r}: not a controller of this run"
            )
            return
        if not self.sender_may_speak(name, info):
            return
        if isinstance(self.protocol, Lockstep):
            self.act(self.protocol.setpoint(name, setpoint, t_ns))
        else:
            self.act(self.protocol.setpoint(name, setpoint, t_ns, now))

    def act(self, events: list[Event]) -> None:
        """Carry out the protocol's decisions, in order: publish, log, announce a switch."""
        for event in events:
            if isinstance(event, Applied):
                self.publish_applied(event)
            elif isinstance(event, Refused):
                self.throttled.error(
                    f"rejected {event.decision}",  # one key per reason: a nonfinite is not hidden by a too_old
                    f"rejected pressure/setpoint from {event.name!r} stamped {event.stamp_s:.6f} s "
                    f"at {event.now_s:.6f} s: {event.decision}",
                )
            elif isinstance(event, Late):
                self.throttled.warning(
                    "late",
                    f"pressure/setpoint from {event.name!r} stamped {event.stamp_s:.6f} s came at "
                    f"{event.now_s:.6f} s, after its tick was closed: taken by the watchdog, not published",
                )
            elif isinstance(event, Switched):
                self.throttled.info("drives", f"t={event.t_s:.3f} s: controller '{event.active}' drives the regulator")
                self.active_pub.publish(String(data=event.active))

    def sender_may_speak(self, name: str, info: Mapping[str, Any] | None) -> bool:
        """False (and the safe pressure latched) if another live publisher already speaks for `name`."""
        gid = (info or {}).get("publisher_gid")
        if not gid:  # no sender id from this middleware: nothing to check against
            return True
        sender = bytes(gid["data"])
        if sender in self._conflicting:
            self.senders.conflicts += 1
            return False
        other = self.senders.check(name, sender, self._setpoint_publishers)
        if other is None:
            return True
        self._conflicting.add(sender)
        names = self._setpoint_publishers()
        who = " and ".join(sorted({names.get(other, "a node that left"), names.get(sender, "an unnamed node")}))
        self.stop_now(f"two publishers claim controller {name[:64]!r}: {who}", "claim")
        return False

    def _setpoint_publishers(self) -> dict[bytes, str]:
        """The publishers on pressure/setpoint now: endpoint id -> node name with its namespace."""
        return {
            bytes(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self.get_publishers_info_by_topic(self.setpoint_sub.topic_name)
        }

    def stop_now(self, via: str, kind: str) -> None:
        """Emergency stop: safe pressure published at once and latched (`Lockstep.stop`: stamped the next
        tick if this tick's pressure is already out)."""
        self.publish_applied(self.protocol.stop(via))
        self.throttled.error(  # one key per kind: a flood of topic stops cannot hide a claim's stop
            f"emergency_stop {kind}", f"EMERGENCY STOP via {via}: safe pressure, latched until regulator/reset"
        )

    def on_emergency_stop(self, msg: Bool) -> None:
        action = self.holds.on_topic(bool(msg.data))
        if action == "stop":
            self.stop_now("emergency_stop topic", "topic")
        elif action == "released":
            self.throttled.warning("released", "emergency_stop released; regulator/reset may now clear the stop")

    def on_emergency_stop_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Stop, then answer once the subscribers (the plant) acknowledged the safe pressure.

        Fused rig side (`applied_listener`): the plant took it by a direct call already, and no wait: the
        wait holds the node lock, which the plant's tick shares there, so one reliable subscriber that
        acknowledges nothing (a paused process) would keep the safe pressure from the plant's source for
        the whole ESTOP_ACK_TIMEOUT_S (20 periods at 100 Hz; test/test_review_fused_rate.py)."""
        self.holds.on_service_stop()
        self.stop_now("regulator/emergency_stop service", "service")
        fused = self.applied_listener is not None
        acked = self.applied_pub.wait_for_all_acked(Duration(seconds=0 if fused else ESTOP_ACK_TIMEOUT_S))
        detail = (
            f"{'handed to the plant of this process; ' if fused else ''}"
            f"{'acknowledged by' if acked else 'NOT yet acknowledged by'} "
            f"{self.applied_pub.get_subscription_count()} subscribers of pressure/applied"
        )
        return services.respond(response, services.stop_answer(self.regulator.applied.tolist(), "applied", detail))

    def on_release_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Release a service stop, so that `regulator/reset` may clear it; the safe pressure stays latched
        until that reset."""
        answer = self.holds.release()
        self.throttled.warning("release_stop", f"regulator/release_stop: {answer.message}")
        return services.respond(response, answer)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Clear a latched stop once no stop is held; forget the sender bindings."""
        who = services.node_names(self.get_publishers_info_by_topic(self.estop_sub.topic_name))
        answer = self.holds.refuse_reset(who, self.regulator.latched_summary())
        if answer is None:
            cleared = self.protocol.reset()
            self.senders.clear()
            self._conflicting.clear()
            answer = services.reset_answer(cleared, who)
        self.throttled.warning("reset", f"regulator reset ({answer.message})")
        return services.respond(response, answer)

    def on_select(self, msg: String) -> None:
        try:
            when, name = self.selector.request(msg.data, self.own_now_s())
        except ValueError as err:
            self.refused_requests += 1
            self.throttled.error("select", f"ignored select_controller: {err}")
            return
        self.throttled.info("switch", f"switch requested: {name} at t={when:.3f} s")

    def on_tick(self, msg: JointState, info: dict | None) -> None:
        """Lockstep (the only mode with a state subscription): a state of the plant, the clock source
        (`pam_ros.provenance.RunPublisher`), is served; a stray's states are no ticks of the plant."""
        assert self.clock_source is not None, "the regulator reads state in lockstep only"
        if self.clock_source.accepts(info):
            self.serve_tick(msg)

    def serve_tick(self, msg: JointState) -> None:
        """One state of the plant (`Lockstep.state`); /diagnostics once per second of sim time (every
        control_rate_hz states)."""
        assert isinstance(self.protocol, Lockstep), "ticks are served in lockstep only"
        self.ticks += 1
        self.act(self.protocol.state(messages.stamp_ns(msg.header.stamp)))
        if self.ticks % max(int(self.rig.timing.control_rate_hz), 1) == 0:
            self.publish_diagnostics(msg.header.stamp)

    def on_wall_diagnostics(self) -> None:
        """Realtime: /diagnostics once a second (wall), stamped with the wall time."""
        self.publish_diagnostics(messages.time_msg(time.time_ns()))

    def on_wall_tick(self) -> None:
        """Realtime: due switches and the watchdog (`Realtime.watch`)."""
        assert isinstance(self.protocol, Realtime), "the wall timer runs in realtime only"
        self.act(self.protocol.watch())

    def publish_applied(self, applied: Applied) -> None:
        msg = messages.pressures_msg(applied.stamp_ns, self.rig.chambers, applied.pressures, applied.source)
        self.applied_pub.publish(msg)
        if self.applied_listener is not None:
            self.applied_listener(msg)

    def publish_diagnostics(self, stamp: Time) -> None:
        c = self.regulator.counters
        level, message = (1, "watchdog: stale setpoints, failing safe") if self.regulator.stale else (0, "ok")
        if self.regulator.latched:
            level, message = 2, f"latched safe: {self.regulator.latched_summary()}"
        self.diagnostics.publish(
            stamp,
            {
                "applied_pa": self.regulator.applied.tolist(),
                "accepted": c.accepted,
                "rejected_nonfinite": c.rejected_nonfinite,
                "rejected_wrong_length": c.rejected_wrong_length,
                "rejected_out_of_order": c.rejected_out_of_order,
                "rejected_future": c.rejected_future,
                "rejected_too_old": c.rejected_too_old,
                "foreign_setpoints": self.foreign,
                "refused_select_requests": self.refused_requests,
                "malformed": self.malformed,
                "clipped": c.clipped,
                "slew_limited": c.slew_limited,
                "stale_events": c.stale_events,
                "watchdog": "stale" if self.regulator.stale else "ok",
                "active_controller": self.selector.active,
                "standby_setpoints_dropped": self.protocol.standby,
                "latched": self.regulator.latched_summary() or "no",
                "rejected_latched": c.rejected_latched,
                "rejected_second_sender": self.senders.conflicts,
                "sender_rebinds": self.senders.rebinds,
                "refused_parameter_changes": self.parameter_service.refused,
                "parameter_requests_too_large": self.parameter_service.too_large,
                "parameter_requests_too_frequent": self.parameter_service.too_frequent,
                **self._lockstep_counters(),
                **self._latency_summary(),
            },
            level,
            message,
        )

    def _lockstep_counters(self) -> dict[str, int]:
        """What only lockstep counts: ticks closed late or waited for, setpoints or states it set aside, and a
        stray's states on the clock. Realtime has no tick to close or wait for and no state subscription:
        none reported, not a 0."""
        if self.clock_source is None or not isinstance(self.protocol, Lockstep):  # realtime
            return {}
        lockstep = self.protocol
        return {
            "late_not_published": lockstep.late,
            "held_ticks_waited_for_controller": lockstep.waited_for_controller,
            "held_ticks_waited_in_vain": lockstep.waits_in_vain,
            "pending_setpoints_dropped": lockstep.pending_dropped,
            "old_states": lockstep.old_states,
            "foreign_states": self.clock_source.dropped,
        }

    def _latency_summary(self) -> dict[str, str]:
        """Realtime: p50 / p99 / max of the sensor-to-command latency since the last report [ms]."""
        summary = latency_summary(self._latency_ms)
        self._latency_ms.clear()
        return summary

    def close(self) -> None:
        """Final counters to /diagnostics (what arrived after the last tick counts too), then flush."""
        self.publish_diagnostics(messages.time_msg(round(self.own_now_s() * NS_PER_S)))
        wait_acked([self.applied_pub, self.active_pub, self.diagnostics.publisher])


NODE_SPEC = NodeSpec(RegulatorNode, close=lambda n: n.close())


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
