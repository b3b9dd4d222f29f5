"""`regulator`: the pressure-regulator driver node, backend `sim`, with the controller selector.

Takes pressure/setpoint, lets through only the active controller's (`pam_control.selector`),
applies `pam_control.regulator.PressureRegulator` (NaN/inf rejected, clamp, slew, watchdog)
and publishes pressure/applied with the setpoint's stamp and source; the simulated plant
consumes it (its model holds the regulator's lag). Each plant tick (state) first applies
due controller switches (`select_controller`, `selector.schedule`), then the watchdog:
setpoints older than `stale_periods` periods make it publish the safe (or held) pressure
for that tick itself, with source `watchdog`.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_interfaces import messages, topics
from pam_interfaces.rig import rig_section
from pam_interfaces.ros_support import (
    LATCHED_QOS,
    STREAM_QOS,
    Diagnostics,
    GraphBarrier,
    NodeSpec,
    data_subscription,
    node_kwargs,
    node_parameters,
    parameter,
    run_nodes,
    wait_acked,
    wall_timer,
)

NS_PER_S = messages.NS_PER_S


class RegulatorNode(Node):
    """Adapts the regulator core to setpoint/applied topics and the plant tick."""

    def __init__(self) -> None:
        super().__init__("regulator", **node_kwargs())
        self.rig = rig_section(node_parameters(self))
        self.regulator = PressureRegulator(self.rig.limits, self.rig.watchdog, len(self.rig.chambers),
                                           self.rig.timing.period_s)
        self.lockstep = self.rig.timing.mode == "lockstep"
        period = self.rig.timing.period_s
        self.selector = Selector(active=str(parameter(self, "selector.active", "")),
                                 fallback=str(parameter(self, "selector.fallback", "")),
                                 stale_after_s=self.rig.watchdog.stale_periods * period)
        for request in parameter(self, "selector.schedule", [""]):
            if request:
                self.selector.request(str(request), 0.0)
        self.now_s = 0.0
        self.standby = 0
        ns = self.rig.namespace
        self.applied_pub = self.create_publisher(JointState, topics.resolve(ns, topics.APPLIED), STREAM_QOS)
        self.setpoint_sub = data_subscription(
            self, JointState, topics.resolve(ns, topics.SETPOINT), self.on_setpoint)
        self.state_sub = data_subscription(
            self, JointState, topics.resolve(ns, topics.STATE), self.on_tick)
        self.active_pub = self.create_publisher(String, topics.resolve(ns, topics.ACTIVE_CONTROLLER), LATCHED_QOS)
        self.select_sub = data_subscription(
            self, String, topics.resolve(ns, topics.SELECT_CONTROLLER), self.on_select)
        self.estop_sub = data_subscription(
            self, Bool, topics.resolve(ns, topics.EMERGENCY_STOP), self.on_emergency_stop)
        self.reset_srv = self.create_service(Trigger, topics.resolve(ns, topics.RESET_SERVICE), self.on_reset)
        self.diagnostics = Diagnostics(self, "regulator")
        self.barrier = GraphBarrier(self, "regulator", ns)
        self.barrier.watch_publisher(topics.APPLIED, self.applied_pub)
        self.barrier.watch_publisher(topics.ACTIVE_CONTROLLER, self.active_pub)
        self.active_pub.publish(String(data=self.selector.active))
        self.barrier.watch_subscription(topics.SETPOINT, self.setpoint_sub)
        self.barrier.watch_subscription(topics.STATE, self.state_sub)
        self.ticks = 0
        self.malformed = 0
        self._latency_ms: list[float] = []
        if not self.lockstep:
            wall_timer(self, self.rig.timing.period_s, self.on_wall_tick, data=True)

    def on_setpoint(self, msg: JointState) -> None:
        if not self.lockstep:  # sensor-to-command: the state's sample time to this setpoint's arrival
            self._latency_ms.append((time.time_ns() - messages.stamp_ns(msg.header.stamp)) / 1e6)
        try:
            setpoint = messages.pressures_of(msg, self.rig.chambers)
        except ValueError as err:
            self.malformed += 1
            self.get_logger().error(f"rejected pressure/setpoint: {err}", throttle_duration_sec=1.0)
            return
        t_ns = messages.stamp_ns(msg.header.stamp)
        self.advance_selector(t_ns / NS_PER_S)  # a setpoint may arrive before its tick's state
        if not self.selector.accepts(msg.header.frame_id, t_ns / NS_PER_S):
            self.standby += 1
            return
        before = self.regulator.counters.rejected_nonfinite
        applied = self.regulator.apply(setpoint, t_ns / NS_PER_S)
        if self.regulator.counters.rejected_nonfinite > before:
            self.get_logger().error(f"rejected non-finite pressure/setpoint {setpoint.tolist()}",
                                    throttle_duration_sec=1.0)
        self.publish_applied(t_ns, applied, msg.header.frame_id)

    def on_emergency_stop(self, msg: Bool) -> None:
        if msg.data:
            t_ns = round(self.now_s * NS_PER_S)
            self.publish_applied(t_ns, self.regulator.emergency_stop(self.now_s), "emergency_stop")
            self.get_logger().error("EMERGENCY STOP: safe pressure, latched until regulator/reset")

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.regulator.reset()
        response.success = True
        response.message = f"cleared: {was}" if was else "nothing was latched"
        self.get_logger().warning(f"regulator reset ({response.message})")
        return response

    def on_select(self, msg: String) -> None:
        try:
            self.selector.request(msg.data, self.now_s)
        except ValueError as err:
            self.get_logger().error(f"ignored select_controller: {err}")
            return
        self.get_logger().info(f"switch requested: {msg.data!r}")

    def on_tick(self, msg: JointState) -> None:
        """Lockstep watchdog: a tick whose setpoint is stale gets the fail-safe pressure."""
        self.ticks += 1
        t_ns = messages.stamp_ns(msg.header.stamp)
        self.now_s = t_ns / NS_PER_S
        self.advance_selector(self.now_s)
        if self.lockstep and self.regulator.check_stale(self.now_s):
            self.publish_applied(t_ns, self.regulator.applied, "watchdog")
        if self.ticks % max(int(self.rig.timing.control_rate_hz), 1) == 0:
            self.publish_diagnostics(msg.header.stamp)

    def advance_selector(self, t_s: float) -> None:
        """Apply the switches due at t_s (idempotent: the tick's state and setpoints both call it)."""
        if self.selector.tick(t_s):
            self.get_logger().info(f"t={t_s:.3f} s: controller '{self.selector.active}' drives the regulator")
            self.active_pub.publish(String(data=self.selector.active))

    def on_wall_tick(self) -> None:
        t_ns = self.get_clock().now().nanoseconds
        self.advance_selector(t_ns / NS_PER_S)
        if self.regulator.check_stale(t_ns / NS_PER_S):
            self.publish_applied(t_ns, self.regulator.applied, "watchdog")

    def publish_applied(self, t_ns: int, applied: np.ndarray, source: str) -> None:
        self.applied_pub.publish(messages.pressures_msg(t_ns, self.rig.chambers, applied, source))

    def publish_diagnostics(self, stamp) -> None:
        c = self.regulator.counters
        level, message = (1, "watchdog: stale setpoints, failing safe") if self.regulator.stale else (0, "ok")
        if self.regulator.latched:
            level, message = 2, f"latched safe: {self.regulator.latched}"
        self.diagnostics.publish(stamp, {
            "applied_pa": self.regulator.applied.tolist(), "accepted": c.accepted,
            "rejected_nonfinite": c.rejected_nonfinite, "rejected_out_of_order": c.rejected_out_of_order,
            "malformed": self.malformed, "clipped": c.clipped, "slew_limited": c.slew_limited,
            "stale_events": c.stale_events, "watchdog": "stale" if self.regulator.stale else "ok",
            "active_controller": self.selector.active, "standby_setpoints_dropped": self.standby,
            "latched": self.regulator.latched or "no", "rejected_latched": c.rejected_latched,
            **self._latency_summary(),
        }, level, message)

    def _latency_summary(self) -> dict[str, str]:
        """Realtime: p50 / p99 / max of the sensor-to-command latency since the last report [ms]."""
        if not self._latency_ms:
            return {}
        samples = np.asarray(self._latency_ms)
        self._latency_ms.clear()
        return {"latency_ms_p50": f"{np.percentile(samples, 50):.3f}",
                "latency_ms_p99": f"{np.percentile(samples, 99):.3f}",
                "latency_ms_max": f"{samples.max():.3f}", "latency_samples": str(len(samples))}

    def close(self) -> None:
        """Final counters to /diagnostics (what arrived after the last tick counts too), then flush."""
        self.publish_diagnostics(messages.time_msg(round(self.now_s * NS_PER_S)))
        wait_acked([self.applied_pub, self.active_pub, self.diagnostics.publisher])


NODE_SPEC = NodeSpec(RegulatorNode, close=lambda n: n.close())


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
