"""`plant_sim`: the simulated rig as a node; the clock source of the graph. `PlantNode` also
serves `plant_daq` (pam_hw) with a DAQ source in place of the simulation.

Lockstep (default): publish state, pressure/measured (and /clock every
`rig.timing.clock_period_s`) for tick k, wait for
pressure/applied stamped k, integrate one period, repeat. A command that does not come
within `rig.timing.lockstep_timeout_s` (wall) is reported on the log and /diagnostics,
and the last applied pressure is held for that period. Realtime: a wall timer ticks.
The run ends after `run.duration_s` (the last tick also waits for its command).

The plant listens to the regulator alone: applied pressures are clamped to the rig's
[pressure_min_pa, pressure_max_pa] before anything moves (counted); it watches the applied
stream itself: when more than `rig.watchdog.stale_periods` of its own periods in a row
pass without a new command (realtime: its timer ticks; lockstep: timed-out periods), the
safe pressure, logged and counted, so with stale_periods = 1 the second period without a
command is at the safe pressure (2 periods after the last command was applied); and every
`PUBLISHER_CHECK_PERIOD_S` (wall, a timer of the data loop: a graph query, never per message) it checks who publishes on
pressure/applied: any publisher other than the run's regulator node puts the source at the
safe pressure, is reported on /diagnostics and the log, and ends the run non-zero (exit 3).

Long because: one node whose lockstep handshake, realtime timer, stale watch and publisher check
share the plant's state; the dynamics are in `pam_sim.plant`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np
from rclpy.node import Node
from rclpy.subscription import MessageInfo
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from pam_interfaces import messages, topics
from pam_interfaces.rig import MISSED_FACTOR, RigConfig, rig_section
from pam_interfaces.signals import Measurement
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.diagnostics import Diagnostics
from pam_ros.endpoints import role_endpoints, wall_timer
from pam_ros.logs import ThrottledLog
from pam_ros.params import node_kwargs, node_parameters, parameter
from pam_ros.runner import NodeSpec, run_nodes
from pam_sim.plant import Plant

NS_PER_S = messages.NS_PER_S
PUBLISHER_CHECK_PERIOD_S = 0.2  # wall; who publishes pressure/applied (a graph query, never per message)
REGULATOR_NODE = "regulator"
UNNAMED_CHECKS_MAX = 5  # an unnamed publisher (within the expected count) may stay so for 1 s


class PlantSource(Protocol):
    """Where measurements come from and commands go: the simulation or a DAQ."""

    def measure(self) -> Measurement: ...

    def apply(self, pressures_pa: np.ndarray) -> None: ...

    def safe(self) -> None:
        """Outputs at the safe pressure now (before the run ends on a fault)."""

    def close(self) -> None: ...


class SimulatedSource:
    """`pam_sim.plant.Plant` as a source: apply = integrate one control period."""

    def __init__(self, parameters: dict[str, Any], rig: RigConfig) -> None:
        self.plant = Plant(parameters.get("plant"), rig.timing.period_s, rig.timing.integration_step_s)
        self.plant.check_rig(rig)

    def measure(self) -> Measurement:
        return self.plant.measure()

    def apply(self, pressures_pa: np.ndarray) -> None:
        self.plant.advance(pressures_pa)

    def safe(self) -> None:
        """Nothing to write: the simulation stops with the run, it does not integrate any further."""

    def close(self) -> None:
        """Nothing to release."""


class PlantNode(Node):
    """Adapts a plant source to topics, the clock and the lockstep protocol."""

    def __init__(
        self,
        name: str = "plant_sim",
        make_source: Callable[[dict[str, Any], RigConfig], PlantSource] = SimulatedSource,
        *,
        applied_direct: bool = False,
    ) -> None:
        """`applied_direct`: pressure/applied comes by direct calls of `take_applied` from the regulator
        node of this process (`pam_sim.rig_side_node`), not over DDS."""
        super().__init__(name, **node_kwargs())
        self.throttled = ThrottledLog(self.get_logger())  # per-message lines: cheap when suppressed
        parameters = node_parameters(self)
        self.rig = rig_section(parameters)
        timing = self.rig.timing
        self.source = make_source(parameters, self.rig)
        duration = float(parameter(self, "run.duration_s", self.rig.defaults.duration_s))
        self.period_ns = round(timing.period_s * NS_PER_S)
        self.clock_every_ticks = timing.clock_every_ticks
        self.last_tick = round(duration / timing.period_s)
        self.lockstep = timing.lockstep
        self.tick = -1
        self.safe_pressure = np.full(len(self.rig.chambers), self.rig.limits.safe_pressure_pa)
        self.applied = self.safe_pressure.copy()
        self.timeouts = 0
        self.ignored = 0
        self.clamped = 0  # applied pressures outside the rig's limits, clamped before use
        self.foreign_applied = 0  # applied pressures from a publisher other than the run's regulator, dropped
        self._regulator_gids: set[bytes] = set()  # endpoints found to be the run's regulator
        self._foreign_gids: set[bytes] = set()
        self.stale_events = 0  # times the applied stream went stale and the plant went safe itself
        self.missed_periods = 0  # consecutive periods completed without a new command
        self._new_command = False  # realtime: an applied pressure came since the last tick
        self._stale = False
        self.done = False
        self.exit_code = 0
        self._tick_wall = 0.0
        self._wall_start = 0.0
        self._current_stamp_ns = 0
        self.late_ticks = 0  # realtime: samples more than MISSED_FACTOR periods after the one before
        self._late_after_ns = MISSED_FACTOR * self.period_ns

        ns = self.rig.namespace
        direct = (topics.APPLIED,) if applied_direct else ()
        self.endpoints = role_endpoints(
            self, "plant", ns, {topics.APPLIED: self.on_applied}, lockstep=self.rig.timing.lockstep, direct=direct
        )
        self.clock_pub = self.endpoints.publishers[topics.CLOCK]
        self.state_pub = self.endpoints.publishers[topics.STATE]
        self.measured_pub = self.endpoints.publishers[topics.MEASURED]
        self.diagnostics = Diagnostics(self, "plant_sim")
        self.barrier = GraphBarrier(
            self,
            "plant",
            ns,
            lockstep=self.rig.timing.lockstep,
            on_ready=self.start,
            direct=("regulator",) if applied_direct else (),
        )
        self.barrier.watch(self.endpoints)
        self.watch_timer: Timer | None = None
        self.applied_topic = topics.resolve(ns, topics.APPLIED)
        self.expected_regulators = topics.expected_publishers(topics.APPLIED, self.barrier.roles)
        self._unnamed_checks = 0
        # on the data loop, between ticks: on the executor thread (its wake-up, its node lock around the
        # callback, its graph query) it comes between a due 1 kHz tick and the data loop: measured there,
        # 30 of a run's 39 late ticks (> 1.5 periods) fall on the checks, 0.2 s apart
        self.publisher_timer = wall_timer(self, PUBLISHER_CHECK_PERIOD_S, self.check_applied_publishers, data=True)

    def check_applied_publishers(self) -> None:
        """Only the run's regulator may publish pressure/applied; anyone else ends the run safe."""
        if self.done:
            return
        regulator = f"{self.rig.namespace.rstrip('/')}/{REGULATOR_NODE}"
        endpoints = self.get_publishers_info_by_topic(self.applied_topic)
        names = [f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in endpoints]
        unnamed = [n for n in names if topics.UNKNOWN_NODE in n]  # discovered before its node's name (a race)
        foreign = [n for n in names if n != regulator and n not in unnamed]
        self._unnamed_checks = self._unnamed_checks + 1 if unnamed else 0
        if foreign or len(names) > self.expected_regulators or self._unnamed_checks > UNNAMED_CHECKS_MAX:
            self.fail_safe(
                f"pressure/applied has publishers {sorted(names)}; only {self.expected_regulators} x "
                f"{regulator} may publish there"
            )

    def start(self) -> None:
        """Tick 0, once every node of the run is connected (and only the regulator publishes commands)."""
        self.check_applied_publishers()
        if self.done:
            return
        self._wall_start = time.monotonic()
        self.get_logger().info(
            f"graph ready ({', '.join(self.barrier.roles)}); {self.rig.timing.mode} run of {self.last_tick} periods"
        )
        if self.lockstep:
            self.watch_timer = wall_timer(self, 0.05, self.check_timeout)
        else:
            self.watch_timer = wall_timer(self, self.rig.timing.period_s, self.realtime_tick, data=True)
        self.publish_tick()

    def now_ns(self) -> int:
        return self.tick * self.period_ns

    def publish_tick(self) -> None:
        """Advance the tick counter and publish clock, state and pressures for it."""
        self.tick += 1
        t_ns = self.now_ns() if self.lockstep else time.time_ns()
        try:
            measurement = self.source.measure()
        except RuntimeError as err:  # a DAQ fault: outputs safe, stop the run
            self.tick -= 1  # no state for it: `tick` stays the count of states published (the summary's)
            self.fail(str(err))
            return
        if not self.lockstep and self._current_stamp_ns and t_ns - self._current_stamp_ns > self._late_after_ns:
            self.late_ticks += 1  # a missed deadline on the plant's own clock, whatever the recorder keeps
        stamp = messages.time_msg(t_ns)
        state = messages.state_msg(
            t_ns, self.rig.outputs, measurement.position, measurement.velocity, measurement.effort
        )
        self.state_pub.publish(state)
        self.measured_pub.publish(messages.pressures_msg(t_ns, self.rig.chambers, measurement.pressure_pa))
        if self.tick % self.clock_every_ticks == 0:  # after the data: off the critical path
            self.clock_pub.publish(Clock(clock=stamp))
        self._tick_wall = time.monotonic()
        self._current_stamp_ns = t_ns

    def applied_sender_ok(self, info: Mapping[str, Any] | None) -> bool:
        """True if this pressure/applied comes from the run's regulator (by its DDS endpoint id).

        The periodic publisher check alone leaves PUBLISHER_CHECK_PERIOD_S in which another
        publisher's pressures would be applied unslewed (and, in lockstep, advance the plant). A new
        endpoint id costs one graph query; a foreign one is dropped and ends the run safe at once."""
        gid = (info or {}).get("publisher_gid")
        if not gid:  # no sender id from this middleware: the periodic check only
            return True
        sender = bytes(gid["data"])
        if sender in self._regulator_gids:
            return True
        if sender in self._foreign_gids:
            self.foreign_applied += 1
            return False
        endpoints = self.get_publishers_info_by_topic(self.applied_topic)
        name = next(
            (f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in endpoints if bytes(e.endpoint_gid) == sender),
            None,
        )
        if name is None:  # its data came before discovery listed it: dropped, judged again next time
            self.foreign_applied += 1
            return False
        if len(endpoints) <= self.expected_regulators:
            if name == f"{self.rig.namespace.rstrip('/')}/{REGULATOR_NODE}":
                self._regulator_gids.add(sender)
                return True
            if topics.UNKNOWN_NODE in name:  # listed, its node not named yet (within the count): judged again next time
                return True
        self._foreign_gids.add(sender)
        self.foreign_applied += 1  # before the fault report, which carries the counters
        self.check_applied_publishers()
        if not self.done:
            self.fail_safe(
                f"pressure/applied from {name or 'an unknown publisher'}; only "
                f"{self.expected_regulators} x {self.rig.namespace.rstrip('/')}/{REGULATOR_NODE} "
                "may publish there"
            )
        return False

    def on_applied(self, msg: JointState, info: MessageInfo | None) -> None:
        if self.applied_sender_ok(info):
            self.take_applied(msg)

    def take_applied(self, msg: JointState) -> None:
        """A command from the run's regulator: checked, clamped to the rig's limits, applied."""
        try:
            pressures = messages.pressures_of(msg, self.rig.chambers)
        except ValueError as err:
            self.throttled.error("malformed", f"ignored pressure/applied: {err}")
            self.ignored += 1
            return
        if not np.all(np.isfinite(pressures)):
            self.throttled.error("nonfinite", "ignored pressure/applied with a non-finite value")
            self.ignored += 1
            return
        limits = self.rig.limits
        values = pressures.tolist()  # element-wise Python: a handful of chambers, cheaper than numpy per call
        bounded = [min(max(v, limits.pressure_min_pa), limits.pressure_max_pa) for v in values]
        clamped = pressures
        if bounded != values:
            clamped = np.array(bounded)
            self.clamped += 1
            self.throttled.error(
                "clamped",
                f"pressure/applied {values} Pa outside [{limits.pressure_min_pa}, {limits.pressure_max_pa}]: clamped",
            )
        if not self.lockstep:
            self.applied = clamped
            self._new_command = True
            self._fresh()
            return
        if self.done or messages.stamp_ns(msg.header.stamp) != self._current_stamp_ns:
            self.ignored += 1
            return
        self.applied = clamped
        self.missed_periods = 0
        self._fresh()
        self.complete_period()

    def _fresh(self) -> None:
        if self._stale:
            self._stale = False
            self.throttled.warning("back", "pressure/applied is back: the regulator drives again")

    def go_safe_stale(self, why: str) -> None:
        """No command for more than stale_periods periods: the safe pressure, logged and counted."""
        self.applied = self.safe_pressure.copy()
        if not self._stale:
            self._stale = True
            self.stale_events += 1
            self.throttled.error(
                "stale", f"{why}: safe pressure {self.safe_pressure.tolist()} Pa ({self.stale_events} times so far)"
            )
            self.publish_diagnostics(level=2, message=f"applied stream stale: {why}")

    def complete_period(self) -> None:
        if self.tick >= self.last_tick:
            self.finish()
            return
        if self._apply(self.applied):
            self.publish_tick()

    def _apply(self, pressures: np.ndarray) -> bool:
        try:
            self.source.apply(pressures)
        except RuntimeError as err:
            self.fail(str(err))
            return False
        return True

    def fail_safe(self, reason: str) -> None:
        """Put the source at the safe pressure, then report and end non-zero."""
        self.applied = self.safe_pressure.copy()
        try:
            self.source.safe()
        finally:
            self.fail(reason)

    def fail(self, reason: str) -> None:
        """A source fault: the source is already at its safe output; report and end non-zero."""
        self.get_logger().error(f"plant source fault, outputs safe: {reason}")
        self.publish_diagnostics(level=2, message=f"fault: {reason}")
        self.exit_code = 3
        self.done = True

    def check_timeout(self) -> None:
        if self.done or self.tick < 0:
            return
        if time.monotonic() - self._tick_wall > self.rig.timing.lockstep_timeout_s:
            self.timeouts += 1
            self.missed_periods += 1
            if self.missed_periods > self.rig.watchdog.stale_periods:
                self.go_safe_stale(f"no pressure/applied for {self.missed_periods} periods")
            self.get_logger().error(
                f"lockstep timeout: no pressure/applied for t={self.now_ns() / NS_PER_S:.3f} s within "
                f"{self.rig.timing.lockstep_timeout_s} s; holding {self.applied.tolist()} Pa"
            )
            self.publish_diagnostics(level=1, message="lockstep timeout")
            self.complete_period()

    def realtime_tick(self) -> None:
        if self.done:
            return
        if self.tick >= self.last_tick:
            self.finish()
            return
        self.missed_periods = 0 if self._new_command else self.missed_periods + 1
        self._new_command = False
        if self.missed_periods > self.rig.watchdog.stale_periods:
            self.go_safe_stale(f"no pressure/applied for {self.missed_periods} periods")
        if self._apply(self.applied):
            self.publish_tick()

    def publish_diagnostics(self, level: int = 0, message: str = "ok") -> None:
        wall = time.monotonic() - self._wall_start
        sim = max(self.tick, 0) * self.period_ns / NS_PER_S
        self.diagnostics.publish(
            messages.time_msg(self._current_stamp_ns),
            {
                "tick": self.tick,
                "late_ticks": self.late_ticks,
                "lockstep_timeouts": self.timeouts,
                "ignored_commands": self.ignored,
                "clamped_commands": self.clamped,
                "applied_stale_events": self.stale_events,
                "foreign_applied_dropped": self.foreign_applied,
                "sim_time_s": f"{sim:.6f}",
                "wall_time_s": f"{wall:.3f}",
                "real_time_factor": f"{sim / wall:.3f}" if wall > 0 else "0",
            },
            level,
            message,
        )

    def finish(self) -> None:
        self.done = True
        self.publish_diagnostics(message="run complete")
        if self.timeouts:
            self.get_logger().warning(f"run complete with {self.timeouts} lockstep timeouts")
        self.get_logger().info(f"run complete: {self.tick} periods")

    def close(self) -> None:
        self.source.close()
        wait_acked([self.clock_pub, self.state_pub, self.measured_pub, self.diagnostics.publisher])


NODE_SPEC = NodeSpec(PlantNode, finished=lambda n: n.done, close=lambda n: n.close())


def run_plant(make_node: Callable[[], PlantNode]) -> int:
    """Run a plant node built by `make_node` (plant_sim, plant_daq) as its own process."""
    return run_nodes([NodeSpec(make_node, NODE_SPEC.finished, NODE_SPEC.close)])


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
