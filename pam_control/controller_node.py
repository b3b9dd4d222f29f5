"""The controller-node base every law shares: lifecycle, synchronisation, output, timing.

- Lifecycle (ros2/demos lifecycle_py), symmetric: `on_configure` validates the law's YAML
  block (of the parameters read once at construction, `frozen_parameters`: anyone may call the
  lifecycle services, so a configure never reads what a parameter service holds) and builds
  the law, the synchroniser and the endpoints (the controller role's topics of `topics.GRAPH`,
  diagnostics, start-up barrier); `on_activate` resets the law bumplessly;
  `on_deactivate` stops all output (lifecycle publishers publish nothing while inactive);
  `on_cleanup` and `on_shutdown` destroy every endpoint on_configure made.
- Synchronisation (`pam_control.tick_sync`, pure): the law runs once per plant tick, when
  state, pressure/measured and reference of that tick and pressure/applied of the tick
  before have all arrived (lockstep), or on each state with the latest of the others
  (realtime). The node only feeds the synchroniser and runs the law on what it releases.
- Inputs only from their rightful publisher (`pam_ros.provenance`: the plant, the reference
  node, the regulator): a second publisher's messages are dropped and counted
  (`foreign_dropped`), else a stray state stamped on the tick grid ran the law.
- Output goes to pressure/setpoint only (`header.frame_id` = this controller); limits live
  in the regulator, whose selector lets one controller through.
- Hot standby, bumpless: while the applied pressure came from someone else, the law is
  reset every tick to that pressure, so on the tick it is selected its command continues
  from the last applied one.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pam_control.laws import LAWS, ControlLaw, build_law
from pam_control.tick_sync import APPLIED, PRESSURE, REFERENCE, STATE, LatestSync, LockstepSync, tick_sync
from pam_interfaces import messages, topics
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import MISSED_FACTOR, RigConfig, rig_section
from pam_interfaces.signals import Measurement, Reference
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.diagnostics import Diagnostics, percentiles
from pam_ros.endpoints import data_subscription, message_class
from pam_ros.params import freeze_parameters, node_kwargs, node_parameters, parameter
from pam_ros.provenance import RunPublisher
from pam_ros.qos import qos
from pam_ros.runner import run_node

NS_PER_S = messages.NS_PER_S


# The streams the law runs on, by contract topic (topics.GRAPH lists them as the controller's).
SYNC_KINDS = {topics.STATE: STATE, topics.MEASURED: PRESSURE, topics.REFERENCE: REFERENCE, topics.APPLIED: APPLIED}
ROLE = "controller"


class ControllerNode(LifecycleNode):
    """One controller: a law from `controllers.<name>` adapted to the graph."""

    serve_parameters = True  # False: another process serves this node's parameters (the realtime loop's)

    def __init__(self, controller_name: str) -> None:
        super().__init__(controller_name or "controller", **node_kwargs())
        freeze_parameters(self, serve=self.serve_parameters)
        # the run's rig, read once: every configure builds from this copy, never from what a parameter
        # service holds later (a stray cycling the lifecycle gets the same law the run started with)
        self.frozen_parameters: dict[str, Any] = node_parameters(self)
        self.controller_name = str(parameter(self, "controller.name", controller_name or self.get_name()))
        self.autostart = bool(parameter(self, "controller.autostart", True))
        self.result_file = str(parameter(self, "controller.result_file", ""))
        self.rig: RigConfig | None = None
        self.law: ControlLaw | None = None
        self.sync: LockstepSync | LatestSync | None = None
        self.active = False
        self.exit_code = 0
        self._needs_reset = True
        self._compute_s: list[float] = []
        self.ticks = 0
        # realtime: ticks run on a reference more than a period older than their state (the reference node
        # fell behind: starved by ordinary processes, it left the law on references seconds old, unseen)
        self.stale_references = 0
        self._stale_reference_ns = 0.0  # MISSED_FACTOR periods, set with the rig (on_configure)
        self.config_error: ConfigError | None = None
        self.setpoint_pub: Any = None
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.sources: dict[str, RunPublisher] = {}  # resolved topic -> its rightful publisher, for the node's life
        self.diagnostics: Diagnostics | None = None
        self.barrier: GraphBarrier | None = None

    @property
    def message_info_later(self) -> list[str]:
        """The topics this node will read with message info (its sender checks) once configured,
        while it is not yet: `pam_ros.runner` keeps the split spinner for them (`executor: events`
        with `controller.autostart:=false` started an EventsExecutor, whose spin died with
        SystemError at the first input after `ros2 lifecycle set <node> configure`)."""
        if self.subscriptions_by_topic:
            return []
        return [entry.name for entry in topics.GRAPH if ROLE in entry.subscribers and entry.publisher != ROLE]

    # --- lifecycle ------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unconfigured -> inactive: validate the rig and the law's block (`frozen_parameters`, read
        at construction), build the law, the synchroniser and every endpoint (`create_endpoints`). A
        configuration error fails the transition before anything is created: the node stays
        unconfigured, with no endpoint."""
        try:
            parameters = copy.deepcopy(self.frozen_parameters)
            self.rig = rig_section(parameters)
            self.law = build_law(self.rig, parameters, self.controller_name)
        except ConfigError as err:
            self.get_logger().error(str(err))
            self.config_error = err
            return TransitionCallbackReturn.FAILURE
        self.sync = tick_sync(self.rig.timing.lockstep, round(self.rig.timing.period_s * NS_PER_S))
        self._stale_reference_ns = self.rig.timing.period_s * NS_PER_S * MISSED_FACTOR
        self.create_endpoints(self.rig.namespace, self.rig.timing.lockstep)
        self.get_logger().info(f"configured law '{self.controller_name}' on rig '{self.rig.name}'")
        return TransitionCallbackReturn.SUCCESS

    def create_endpoints(self, namespace: str, lockstep: bool) -> None:
        """The controller role's topics of the contract (topics.GRAPH), the diagnostics publisher
        and the start-up barrier watching them: the one place they are made (on_configure)."""
        for entry in topics.GRAPH:
            name = topics.resolve(namespace, entry.name)
            if entry.publisher == ROLE:
                self.setpoint_pub = self.create_lifecycle_publisher(message_class(entry.msg_type), name, qos(entry.qos))
            elif ROLE in entry.subscribers:
                # one per topic for the node's life: a cleanup -> configure (anyone may call the lifecycle
                # services) must not hand the inputs to whoever sends first then (a stray flooding
                # state would take them, and the law would run on its forged position)
                self.sources.setdefault(name, RunPublisher(self, name, entry.name, namespace))
                self.subscriptions_by_topic[entry.name] = data_subscription(
                    self,
                    message_class(entry.msg_type),
                    name,
                    self._feeder(SYNC_KINDS[entry.name], self.sources[name]),
                )
        self.diagnostics = Diagnostics(self, self.controller_name)
        self.barrier = GraphBarrier(self, ROLE, namespace, lockstep=lockstep, on_ready=self._graph_started)
        self.barrier.watch_publisher(topics.SETPOINT, self.setpoint_pub)
        for topic, sub in self.subscriptions_by_topic.items():
            self.barrier.watch_subscription(topic, sub)

    def _graph_started(self) -> None:
        """Every role said graph_ready: each input topic's listed node of the role's name is its source."""
        for source in self.sources.values():
            source.graph_started()

    def destroy_endpoints(self) -> None:
        """Undo `create_endpoints`: publishers, subscriptions, the barrier's topics and timer."""
        if self.barrier is not None:
            self.barrier.destroy()
            self.barrier = None
        if self.diagnostics is not None:
            self.diagnostics.destroy()
            self.diagnostics = None
        for sub in self.subscriptions_by_topic.values():
            self.destroy_subscription(sub)
        self.subscriptions_by_topic.clear()
        if self.setpoint_pub is not None:
            self.destroy_lifecycle_publisher(self.setpoint_pub)
            self.setpoint_pub = None

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Inactive -> active: from here on this controller's setpoints are published (the
        regulator's selector decides whether they drive the rig); the law starts bumplessly,
        reset to the measured state and the last applied pressure on its next tick."""
        result = super().on_activate(state)
        self.active = True
        self._needs_reset = True
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Active -> inactive: no setpoint reaches the regulator after this returns; inputs are
        still synchronised (so a later activation continues from the current tick)."""
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Inactive -> unconfigured: destroy everything on_configure made (endpoints, barrier,
        diagnostics, the law and the synchroniser); configuring again starts from scratch and
        creates no second set of endpoints."""
        self.destroy_endpoints()
        self.law = None
        self.sync = None
        self.rig = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Any primary state -> finalized: no output from here on, every endpoint destroyed
        (as on_cleanup); the law is kept so that `close` can still write its report."""
        self.active = False
        self.destroy_endpoints()
        self.sync = None
        return super().on_shutdown(state)

    # --- data -----------------------------------------------------------------------
    def _feeder(self, kind: str, source: RunPublisher) -> Callable[[Any, Any], None]:
        """The subscription callback of one stream: feed the synchroniser (what the rightful
        publisher sent), run a released tick."""

        def feed(msg: Any, info: Any) -> None:
            if self.sync is None or not source.accepts(info):
                return
            inputs = self.sync.add(kind, messages.stamp_ns(msg.header.stamp), msg)
            if inputs is not None:
                self.control(inputs.state, inputs.pressure, inputs.reference, inputs.applied)

        return feed

    def control(
        self, state: JointState, pressure: JointState, reference: JointTrajectory, applied: JointState | None
    ) -> None:
        """Run the law for one tick and publish its setpoint (if lifecycle-active)."""
        if not self.active or self.law is None or self.rig is None:
            return
        t_ns = messages.stamp_ns(state.header.stamp)
        measurement = Measurement(
            np.asarray(state.position, dtype=float),
            np.asarray(state.velocity, dtype=float),
            np.asarray(state.effort, dtype=float),
            messages.pressures_of(pressure, self.rig.chambers),
        )
        position, velocity, acceleration = messages.reference_of(reference)
        if t_ns - messages.stamp_ns(reference.header.stamp) > self._stale_reference_ns:
            self.stale_references += 1  # it is stamped for the tick it serves, sent one tick ahead
        started = time.perf_counter()
        standby = applied is not None and applied.header.frame_id != self.controller_name
        if self._needs_reset or standby:
            last = (
                np.asarray(applied.effort, dtype=float)
                if applied is not None
                else np.full(len(self.rig.chambers), self.rig.limits.safe_pressure_pa)
            )
            self.law.reset(measurement, last)
            self._needs_reset = False
        setpoint = self.law.compute(t_ns / NS_PER_S, measurement, Reference(position, velocity, acceleration))
        self._compute_s.append(time.perf_counter() - started)
        self.setpoint_pub.publish(messages.pressures_msg(t_ns, self.rig.chambers, setpoint, self.controller_name))
        self.ticks += 1
        if self.ticks % max(int(self.rig.timing.control_rate_hz), 1) == 0:
            self.publish_diagnostics(state.header.stamp)

    def publish_diagnostics(self, stamp: Time) -> None:
        samples = np.asarray(self._compute_s) * 1e6
        self._compute_s.clear()
        values = {
            "controller": self.controller_name,
            "active": self.active,
            "ticks": self.ticks,
            "stale_references": self.stale_references,
            "compute_us_median": f"{percentiles(samples, 50)[0]:.1f}",
            "compute_us_max": f"{samples.max():.1f}",
        }
        report = getattr(self.law, "report", None)
        if report is not None:  # e.g. an autotuning law's phase and result
            values.update({f"law.{k}": v for k, v in report().items()})
        if isinstance(self.sync, LockstepSync):  # stale, overflowing or passed-over messages, since configure
            values["sync_dropped"] = self.sync.dropped.total
        values["foreign_dropped"] = sum(source.dropped for source in self.sources.values())
        assert self.diagnostics is not None  # control() runs only while configured
        self.diagnostics.publish(stamp, values)

    def close(self) -> None:
        """Flush to the recorder; write the law's report (tuning result) if asked to."""
        if self.law is None:
            return
        report = getattr(self.law, "report", None)
        if report is not None and self.result_file:
            import yaml

            Path(self.result_file).write_text(
                yaml.safe_dump(
                    {"controller": self.controller_name, "rig": self.rig.name if self.rig else "", **report()},
                    sort_keys=False,
                )
            )
        publishers = [] if self.diagnostics is None else [self.diagnostics.publisher]
        if self.setpoint_pub is not None:  # None after cleanup or shutdown: nothing left to flush
            publishers.insert(0, self.setpoint_pub)
        wait_acked(publishers)


def make_controller(controller_name: str) -> ControllerNode:
    """Create the node and, with `controller.autostart` (default), configure and activate it."""
    node = ControllerNode(controller_name)
    if node.autostart:
        if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise node.config_error or ConfigError(f"controllers.{node.controller_name}", "configure failed")
        node.trigger_activate()
    return node


def main(controller_name: str = "") -> None:
    """Run the controller named `controller_name` (or by the `controller.name` parameter)."""
    raise SystemExit(run_node(lambda: make_controller(controller_name), close=lambda n: n.close()))


def __getattr__(name: str) -> Callable[[], None]:
    """`main_<law>` for every law: the console script `ros2 run pam_rigs <law>` (setup.py writes one
    per law of `pam_control/laws/`), i.e. `main("<law>")`, the rig's block named after the law."""
    law = name.removeprefix("main_")
    if law == name or law not in LAWS.names():
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

    def main_law() -> None:
        main(law)

    main_law.__name__ = main_law.__qualname__ = name
    main_law.__doc__ = f"`{law}`: the controller of the rig's block `{law}` (law `{law}`)."
    return main_law


if __name__ == "__main__":
    main()
