"""The controller-node base every law shares: lifecycle, synchronisation, output, timing.

- Lifecycle (ros2/demos lifecycle_py): `on_configure` validates the law's YAML block and
  builds the law and the topics; `on_activate` resets the law bumplessly and announces
  itself on active_controller; `on_deactivate` stops all output (lifecycle publishers
  publish nothing while inactive); `on_cleanup` releases everything.
- Synchronisation: the law runs once per plant tick, when state, pressure/measured and
  reference of that tick and pressure/applied of the tick before have all arrived
  (lockstep), or on each state with the latest of the others (realtime).
- Output goes to pressure/setpoint only (`header.frame_id` = this controller); limits live
  in the regulator, whose selector lets one controller through.
- Hot standby, bumpless: while the applied pressure came from someone else, the law is
  reset every tick to that pressure, so on the tick it is selected its command continues
  from the last applied one.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pam_control.laws import ControlLaw, build_law
from pam_interfaces import messages, topics
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import RigConfig, rig_section
from pam_interfaces.ros_support import (
    STREAM_QOS,
    Diagnostics,
    GraphBarrier,
    data_subscription,
    node_kwargs,
    node_parameters,
    parameter,
    run_node,
    wait_acked,
)
from pam_interfaces.signals import Measurement, Reference

NS_PER_S = messages.NS_PER_S


class ControllerNode(LifecycleNode):
    """One controller: a law from `controllers.<name>` adapted to the graph."""

    def __init__(self, controller_name: str) -> None:
        super().__init__(controller_name or "controller", **node_kwargs())
        self.controller_name = str(parameter(self, "controller.name", controller_name or self.get_name()))
        self.autostart = bool(parameter(self, "controller.autostart", True))
        self.result_file = str(parameter(self, "controller.result_file", ""))
        self.rig: RigConfig | None = None
        self.law: ControlLaw | None = None
        self.active = False
        self.exit_code = 0
        self._states: dict[int, JointState] = {}
        self._pressures: dict[int, JointState] = {}
        self._references: dict[int, JointTrajectory] = {}
        self._latest_reference: JointTrajectory | None = None
        self._latest_pressure: JointState | None = None
        self._applied: dict[int, JointState] = {}
        self._last_applied_msg: JointState | None = None
        self._needs_reset = True
        self._compute_s: list[float] = []
        self.ticks = 0
        self.config_error: ConfigError | None = None

    # --- lifecycle ------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the rig and the law's block; create topics. Fails without side effects."""
        try:
            parameters = node_parameters(self)
            self.rig = rig_section(parameters)
            self.law = build_law(self.rig, parameters, self.controller_name)
        except ConfigError as err:
            self.get_logger().error(str(err))
            self.config_error = err
            return TransitionCallbackReturn.FAILURE
        ns = self.rig.namespace
        self.setpoint_pub = self.create_lifecycle_publisher(
            JointState, topics.resolve(ns, topics.SETPOINT), STREAM_QOS)
        self.state_sub = data_subscription(
            self, JointState, topics.resolve(ns, topics.STATE), self.on_state)
        self.pressure_sub = data_subscription(
            self, JointState, topics.resolve(ns, topics.MEASURED), self.on_pressure)
        self.reference_sub = data_subscription(
            self, JointTrajectory, topics.resolve(ns, topics.REFERENCE), self.on_reference)
        self.applied_sub = data_subscription(
            self, JointState, topics.resolve(ns, topics.APPLIED), self.on_applied)
        self.period_ns = round(self.rig.timing.period_s * NS_PER_S)
        self.diagnostics = Diagnostics(self, self.controller_name)
        self.barrier = GraphBarrier(self, "controller", ns)
        self.barrier.watch_publisher(topics.SETPOINT, self.setpoint_pub)
        for topic, sub in ((topics.STATE, self.state_sub), (topics.MEASURED, self.pressure_sub),
                           (topics.REFERENCE, self.reference_sub), (topics.APPLIED, self.applied_sub)):
            self.barrier.watch_subscription(topic, sub)
        self.get_logger().info(f"configured law '{self.controller_name}' on rig '{self.rig.name}'")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From here on this controller drives the regulator; it starts bumplessly."""
        result = super().on_activate(state)
        self.active = True
        self._needs_reset = True
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """No output reaches the regulator after this returns."""
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release topics and the law; the node can be configured again."""
        self.destroy_lifecycle_publisher(self.setpoint_pub)
        for sub in (self.state_sub, self.pressure_sub, self.reference_sub, self.applied_sub):
            self.destroy_subscription(sub)
        self.law = None
        return TransitionCallbackReturn.SUCCESS

    # --- data -----------------------------------------------------------------------
    def on_state(self, msg: JointState) -> None:
        if self.rig is not None and not self._lockstep():
            if self._latest_reference is not None and self._latest_pressure is not None:
                self.control(msg, self._latest_pressure, self._latest_reference, self._last_applied_msg)
            return
        self._states[messages.stamp_ns(msg.header.stamp)] = msg
        self.try_control(messages.stamp_ns(msg.header.stamp))

    def _lockstep(self) -> bool:
        return self.rig is not None and self.rig.timing.mode == "lockstep"

    def on_pressure(self, msg: JointState) -> None:
        self._latest_pressure = msg
        if self._lockstep():  # realtime keeps only the latest: no per-stamp buffers to grow
            self._pressures[messages.stamp_ns(msg.header.stamp)] = msg
            self.try_control(messages.stamp_ns(msg.header.stamp))

    def on_reference(self, msg: JointTrajectory) -> None:
        self._latest_reference = msg
        if self._lockstep():
            self._references[messages.stamp_ns(msg.header.stamp)] = msg
            self.try_control(messages.stamp_ns(msg.header.stamp))

    def on_applied(self, msg: JointState) -> None:
        self._last_applied_msg = msg
        if self._lockstep():
            t_ns = messages.stamp_ns(msg.header.stamp)
            self._applied[t_ns] = msg
            self.try_control(t_ns + self.period_ns)

    def try_control(self, t_ns: int) -> None:
        if not self._lockstep():
            return
        previous = t_ns - self.period_ns
        ready = t_ns in self._states and t_ns in self._pressures and t_ns in self._references
        if ready and (t_ns == 0 or previous in self._applied):
            applied = self._applied.get(previous)
            self.control(self._states.pop(t_ns), self._pressures.pop(t_ns), self._references.pop(t_ns), applied)
            for buffer in (self._states, self._pressures, self._references, self._applied):
                for stale in [k for k in buffer if k < previous]:
                    del buffer[stale]

    def control(self, state: JointState, pressure: JointState, reference: JointTrajectory,
                applied: JointState | None) -> None:
        """Run the law for one tick and publish its setpoint (if lifecycle-active)."""
        if not self.active or self.law is None or self.rig is None:
            return
        t_ns = messages.stamp_ns(state.header.stamp)
        measurement = Measurement(
            np.asarray(state.position, dtype=float), np.asarray(state.velocity, dtype=float),
            np.asarray(state.effort, dtype=float), messages.pressures_of(pressure, self.rig.chambers))
        position, velocity, acceleration = messages.reference_of(reference)
        started = time.perf_counter()
        standby = applied is not None and applied.header.frame_id != self.controller_name
        if self._needs_reset or standby:
            last = (np.asarray(applied.effort, dtype=float) if applied is not None
                    else np.full(len(self.rig.chambers), self.rig.limits.safe_pressure_pa))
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
            "controller": self.controller_name, "active": self.active, "ticks": self.ticks,
            "compute_us_median": f"{np.median(samples):.1f}", "compute_us_max": f"{samples.max():.1f}",
        }
        report = getattr(self.law, "report", None)
        if report is not None:  # e.g. an autotuning law's phase and result
            values.update({f"law.{k}": v for k, v in report().items()})
        self.diagnostics.publish(stamp, values)

    def close(self) -> None:
        """Flush to the recorder; write the law's report (tuning result) if asked to."""
        if self.law is None:
            return
        report = getattr(self.law, "report", None)
        if report is not None and self.result_file:
            import yaml

            Path(self.result_file).write_text(yaml.safe_dump(
                {"controller": self.controller_name, "rig": self.rig.name if self.rig else "", **report()},
                sort_keys=False))
        wait_acked([self.setpoint_pub, self.diagnostics.publisher])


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


def main_zn_pi() -> None:
    """`zn_pi`: Ziegler-Nichols PI / PID (ZN paper)."""
    main("zn_pi")


def main_ct_pid() -> None:
    """`ct_pid`: computed torque + PID (CoRAnT paper)."""
    main("ct_pid")


def main_lqr() -> None:
    """`lqr`: LQR with nonlinear feed-forward (dual-PAM paper)."""
    main("lqr")


def main_cftoc() -> None:
    """`cftoc`: feedforward + CFTOC on a PWA model (CFTOC paper)."""
    main("cftoc")


def main_fuzzy_eso_blf() -> None:
    """`fuzzy_eso_blf`: planning + fuzzy ESO + BLF backstepping (fuzzy-ESO paper)."""
    main("fuzzy_eso_blf")


if __name__ == "__main__":
    main()
