"""The lockstep `held` tick and the fallback hand-over, over DDS with the regulator node alone.

The test node plays the plant (it publishes `state` tick by tick), the controllers `pid`
(active) and `pid_fallback` (standby, the fallback), and a stray node: a second
publisher on `state`. Each scenario scripts who sends what for which tick and reads every
`pressure/applied` the regulator published, so the order of messages is the test's, not
the machine load's. What the regulator must keep:
- one applied pressure per tick: a setpoint that comes after its tick was closed (held or
  watchdog) is refused, not published a second time for that tick under the controller's
  name (the plant had already applied the other one);
- a stray `state` (a second publisher) neither moves the regulator's clock nor makes it
  close the plant's current tick as `held` (which the plant would take as its command);
- the fallback's take-over never pushes the safe pressure later than 2 periods after the
  last good command: setpoints the regulator would refuse (NaN, stamped in the future)
  do not count as the fallback being heard.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[1] / "config"
PERIOD_NS = 10_000_000  # single_pam.yaml: 100 Hz
SETTLE_S = 0.1  # wall time for the regulator to take a message whose effect cannot be seen (order: the script's)
EXPECT_TIMEOUT_S = 10.0  # for an applied pressure that must come (a loaded machine stalls processes)


class ScriptedRig:
    """The regulator node as a subprocess; this test's node is its plant, controllers and a stray."""

    def __init__(self, *extra: str) -> None:
        """`extra`: more regulator arguments (`-p name:=value`)."""
        import rclpy
        from sensor_msgs.msg import JointState

        from pam_interfaces import messages
        from pam_ros.qos import STREAM_QOS

        self.rclpy, self.messages = rclpy, messages
        self.stderr: str | None = None
        self.regulator = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "pam_control.regulator_node",
                "--ros-args",
                "-r",
                "__ns:=/pam",
                "--params-file",
                str(CONFIG / "single_pam.yaml"),
                "-p",
                "graph.roles:=[regulator]",
                "-p",
                "selector.standby:=[pid_fallback]",
                "-p",
                "selector.fallback:=pid_fallback",
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        rclpy.init()
        self.node = rclpy.create_node("scripted_rig")
        self.state = self.node.create_publisher(JointState, "/pam/state", STREAM_QOS)
        self.stray = rclpy.create_node("stray")  # publishes only: never spun
        self.stray_state = self.stray.create_publisher(JointState, "/pam/state", STREAM_QOS)
        self.setpoint = {
            name: self.node.create_publisher(JointState, "/pam/pressure/setpoint", STREAM_QOS)
            for name in ("pid", "pid_fallback")
        }
        from std_msgs.msg import Bool

        self.Bool = Bool
        self.estop = self.node.create_publisher(Bool, "/pam/emergency_stop", STREAM_QOS)
        from std_srvs.srv import Trigger

        self.Trigger = Trigger
        self.reset = self.node.create_client(Trigger, "/pam/regulator/reset")
        self.applied: list[tuple[int, str, float]] = []  # (tick, source, Pa) as published
        self.arrivals: list[float] = []  # monotonic wall time of each applied pressure's arrival
        self.node.create_subscription(JointState, "/pam/pressure/applied", self._on_applied, STREAM_QOS)
        deadline = time.monotonic() + 30.0
        state_readers = 0 if "rig.timing.mode:=realtime" in extra else 1  # realtime: no state subscription
        while (
            self.state.get_subscription_count() < state_readers
            or self.setpoint["pid"].get_subscription_count() < 1
            or self.node.count_publishers("/pam/pressure/applied") < 1
            or self.estop.get_subscription_count() < 1
        ):
            assert self.regulator.poll() is None, self.regulator.stderr.read()[-2000:]
            assert time.monotonic() < deadline, "the regulator never matched"
            rclpy.spin_once(self.node, timeout_sec=0.05)
        self.spin(0.5)  # the applied subscription matched from both sides

    def _on_applied(self, msg) -> None:
        self.arrivals.append(time.monotonic())
        self.applied.append(
            (self.messages.stamp_ns(msg.header.stamp) // PERIOD_NS, msg.header.frame_id, float(msg.effort[0]))
        )

    def spin(self, seconds: float = SETTLE_S) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.005)

    def settle(self, expect: int | None) -> None:
        """Until an applied pressure of tick `expect` is in (it must come), else SETTLE_S."""
        if expect is None:
            self.spin()
            return
        deadline = time.monotonic() + EXPECT_TIMEOUT_S
        while not any(k == expect for k, _, _ in self.applied):
            assert time.monotonic() < deadline, f"no applied pressure for tick {expect}: {self.applied}"
            self.rclpy.spin_once(self.node, timeout_sec=0.005)

    def tick(self, k: int, stray: bool = False, expect: int | None = None) -> None:
        """The plant (or the stray) publishes the state of tick k."""
        msg = self.messages.state_msg(k * PERIOD_NS, ["contraction"], [0.0], [0.0], [0.0])
        (self.stray_state if stray else self.state).publish(msg)
        self.settle(expect)

    def send(self, name: str, k: int, pa: float, expect: int | None = None) -> None:
        self.setpoint[name].publish(self.messages.pressures_msg(k * PERIOD_NS, ["muscle"], [pa], name))
        self.settle(expect)

    def drive(self, ticks: range) -> None:
        """Normal lockstep ticks: both controllers answer every state (the fallback as standby)."""
        for k in ticks:
            self.tick(k)
            self.send("pid_fallback", k, 1e4 * k)
            self.send("pid", k, 1e4 * k, expect=k)

    def call_reset(self) -> str:
        """regulator/reset; its answer."""
        assert self.reset.wait_for_service(timeout_sec=EXPECT_TIMEOUT_S)
        future = self.reset.call_async(self.Trigger.Request())
        self.rclpy.spin_until_future_complete(self.node, future, timeout_sec=EXPECT_TIMEOUT_S)
        assert future.result() is not None, "regulator/reset did not answer"
        return future.result().message

    def close(self) -> str:
        """Stop the regulator (once); its log."""
        if self.stderr is None:
            self.spin(0.3)
            self.stray.destroy_node()
            self.node.destroy_node()
            self.rclpy.shutdown()
            self.regulator.terminate()
            _, self.stderr = self.regulator.communicate(timeout=30)
        return self.stderr

    def per_tick(self) -> dict[int, list[tuple[str, float]]]:
        ticks: dict[int, list[tuple[str, float]]] = {}
        for k, source, pa in self.applied:
            ticks.setdefault(k, []).append((source, pa))
        return ticks


@pytest.fixture
def rig(ros_domain: int):
    scripted = ScriptedRig()
    yield scripted
    scripted.close()


@pytest.mark.graph
def test_a_setpoint_after_its_tick_was_closed_is_not_published_again(rig: ScriptedRig) -> None:
    """pid misses tick 5 (the plant held 40 kPa), then sends 5 and 6 after state 6: each tick is recorded once,
    as the plant applied it (else tick 5 twice, held 40 kPa then pid 0 Pa, the one a bag reader and the standbys
    keep, and tick 6 twice, watchdog then pid, while the plant applied only the first of each)."""
    rig.drive(range(5))
    rig.tick(5)  # pid is late: nothing for tick 5 (nor from the fallback: no take-over here)
    rig.tick(6, expect=6)  # the plant timed out and moved on: tick 5 held, 6 the watchdog's
    rig.send("pid", 5, 5e4)
    rig.send("pid", 6, 6e4)
    for k in (7, 8):
        rig.tick(k)
        rig.send("pid", k, 1e4 * k, expect=k)
    rig.estop.publish(rig.Bool(data=True))  # tick 8's pressure is out: the stop is tick 9's command
    rig.settle(9)
    rig.tick(9, expect=9)
    rig.send("pid", 9, 9e4)
    ticks = rig.per_tick()
    assert ticks[5] == [("held", 4e4)] and ticks[6] == [("watchdog", 0.0)], ticks
    assert ticks[7] == [("pid", 3e4)], ticks  # slewed from the safe pressure the plant really had
    # tick 8 once, pid 60 kPa (a second record, emergency_stop 0 Pa, would be ignored by the plant, kept by bag readers)
    assert ticks[8] == [("pid", pytest.approx(6e4))] and {s for s, _ in ticks[9]} == {"emergency_stop"}, ticks
    assert all(len(v) == 1 for k, v in ticks.items() if k < 9), ticks
    assert all(p == 0.0 for _, p in ticks[9]), ticks  # (tick 9 may come twice, both the stop: the plant takes one)


@pytest.mark.graph
def test_a_stray_state_publisher_cannot_close_the_plants_tick(rig: ScriptedRig) -> None:
    """A second publisher on `state` stamps tick k + 1 while the plant waits for tick k: the regulator neither
    closes tick k as `held` at once (the plant would take that, not pid's command: one tick of loop delay per
    forged message) nor moves its clock (the watchdog would trip with pid in time)."""
    rig.drive(range(5))
    for k in range(5, 10):
        rig.tick(k)
        rig.tick(k + 1, stray=True)
        rig.send("pid_fallback", k, 1e4 * k)
        rig.send("pid", k, 1e4 * k, expect=k)
    ticks = rig.per_tick()
    assert ticks == {k: [("pid", 1e4 * k)] for k in range(10)}, ticks
    stderr = rig.close()
    logged = (
        "/pam/state: a second publisher (/stray) besides /scripted_rig: ignored: the regulator's clock is the plant's"
    )
    assert logged in stderr, stderr[-2000:]


@pytest.mark.graph
@pytest.mark.parametrize("garbage", ["nan", "future"])
def test_a_fallback_sending_refused_setpoints_does_not_delay_the_safe_pressure(rig: ScriptedRig, garbage: str) -> None:
    """pid's last command is tick 4; from tick 5 on the fallback sends only setpoints the regulator refuses
    (NaN, or stamped 1 h ahead). Safe at tick 6, 2 periods after the last good command (not tick 7, 3 periods,
    as it would be if refused setpoints counted as the fallback being heard and the take-over restarted the
    watchdog from them)."""
    rig.drive(range(5))
    for k in range(5, 10):
        rig.tick(k)
        if garbage == "nan":
            rig.send("pid_fallback", k, math.nan)
        else:
            rig.send("pid_fallback", k + 360_000, 5e4)
    ticks = rig.per_tick()
    assert ticks[5] == [("held", 4e4)], ticks
    assert all(ticks[k] == [("watchdog", 0.0)] for k in range(6, 10)), ticks


@pytest.mark.graph
def test_a_live_fallback_takes_over_with_no_safe_tick_between(rig: ScriptedRig) -> None:
    """The fallback takes over with no safe tick between: pid dies after tick 4, the fallback answers every
    tick; tick 5 is held and the fallback's command of tick 6 is the next one applied. A fallback that dies
    one tick after pid (its last setpoint tick 5, never applied) is watched from that setpoint: safe at tick
    7, 2 periods after it and 3 after the last applied command (the price of not racing the fallback)."""
    rig.drive(range(5))
    for k in range(5, 9):
        rig.tick(k, expect=k - 1)
        rig.send("pid_fallback", k, 4e4 + 1e3 * k, expect=k if k > 5 else None)
    for k in range(9, 12):
        rig.tick(k, expect=k - 1)  # the fallback died after tick 8
    ticks = rig.per_tick()
    assert all(len(v) == 1 for v in ticks.values()), ticks
    assert ticks[5] == [("held", 4e4)], ticks
    assert [ticks[k][0][0] for k in (6, 7, 8)] == ["pid_fallback"] * 3, ticks
    assert ticks[9] == [("held", ticks[8][0][1])] and ticks[10] == [("watchdog", 0.0)], ticks


@pytest.mark.graph
def test_a_controller_answering_old_ticks_after_a_trip_is_waited_for(rig: ScriptedRig) -> None:
    """pid is silent for ticks 5-8 (the plant moved on: 5 held, 6-8 the watchdog's, each at once), then
    answers ticks 5 and 6, too old to be taken. Tick 9: the regulator waits for pid's answer to tick 9, which
    is the one applied (slewed from the safe pressure). Were the safe pressure published at once again, the
    plant would run on and a controller slower than the plant-regulator round trip would never get back into
    the window (in test_attacks: 3.6 s of watchdog only)."""
    rig.drive(range(5))
    rig.tick(5)
    for k in (6, 7, 8):
        rig.tick(k, expect=k)  # pid silent since the last state: the hold at once, as before
    rig.send("pid", 5, 5e4)
    rig.send("pid", 6, 6e4)  # too old at tick 8 (stale_periods 1): refused, but pid is answering
    rig.tick(9)
    assert 9 not in rig.per_tick(), rig.per_tick()  # waited: nothing published for tick 9 yet
    rig.send("pid", 9, 9e4, expect=9)
    ticks = rig.per_tick()
    assert ticks[5] == [("held", 4e4)] and all(ticks[k] == [("watchdog", 0.0)] for k in (6, 7, 8)), ticks
    assert ticks[9] == [("pid", pytest.approx(3e4))], ticks  # 3 MPa/s x 10 ms from the safe pressure
    rig.tick(10)
    rig.send("pid", 10, 1e5, expect=10)
    assert rig.per_tick()[10] == [("pid", pytest.approx(6e4))]


@pytest.mark.graph
def test_a_controller_answering_only_too_old_ticks_is_waited_for_once(rig: ScriptedRig) -> None:
    """pid goes silent at tick 5 (trip at 6), then answers every state with a stamp 4 ticks old (too old at
    stale_periods 1: a constant-lag controller, or a stray that took the name of a controller that left
    the graph). One wait: the tick it waited for in vain (7) is closed as held on the next state, later
    ticks get the safe pressure at once until a command of pid is accepted again. Waiting for pid at every
    tick would publish nothing for a tick until the plant's lockstep timeout (2 s on every shipped rig)
    moved it on: lockstep_timeout_s of wall time per tick for the rest of the run (rig safe, run stalled)."""
    rig.drive(range(5))
    rig.tick(5)
    rig.tick(6, expect=6)
    at_once = []
    for k in range(7, 12):
        rig.send("pid", k - 4, 5e4)  # the answer to an old tick, refused as too old
        rig.tick(k)
        at_once.append(k in rig.per_tick())
    ticks = rig.per_tick()
    assert at_once == [False, True, True, True, True], (at_once, ticks)
    assert all(ticks[k] == [("watchdog", 0.0)] for k in range(6, 12)), ticks
    rig.send("pid", 11, 9e4)  # on time for the own clock (tick 11 was closed: taken, not published)
    rig.tick(12)
    rig.spin()
    assert 12 not in rig.per_tick(), rig.per_tick()  # a command was accepted: pid is waited for again
    rig.send("pid", 12, 9e4, expect=12)
    assert rig.per_tick()[12] == [("pid", pytest.approx(3e4))], rig.per_tick()  # one slew step from 0 Pa


@pytest.mark.graph
def test_a_realtime_reset_leaves_no_gap_in_the_applied_stream(ros_domain: int) -> None:
    """Realtime, no controller (dead): the regulator publishes the hold every half period (5 ms). After a
    reset of an emergency stop the watchdog's age restarts in lockstep only (a tick waits for the controller):
    restarted in realtime too, nothing would be published for 1.5-2 periods (max gap 18.4-21.3 ms, one 32.8 ms,
    in 8 of 8 resets), long enough for the plant's own applied watchdog (2 of its periods without a command) to
    go safe and report the regulator's stream as stale. Realtime gaps stay 5.2-9.1 ms."""
    rig = ScriptedRig("-p", "rig.timing.mode:=realtime")
    try:
        gaps_ms = []
        for _ in range(5):
            rig.estop.publish(rig.Bool(data=True))
            rig.spin(0.1)
            rig.estop.publish(rig.Bool(data=False))
            rig.spin(0.1)
            assert rig.call_reset().startswith("cleared: emergency stop")
            reset_s = time.monotonic()
            rig.spin(0.06)
            around = [t for t in rig.arrivals if reset_s - 0.06 <= t <= reset_s + 0.06]
            gaps_ms.append(1e3 * max(b - a for a, b in itertools.pairwise(around)))
        gaps_ms.sort()
        assert gaps_ms[2] < 15.0, gaps_ms  # the median: a trip age of 1.5 periods is >= 15 ms by construction
    finally:
        rig.close()


@pytest.mark.graph
def test_a_realtime_regulator_reads_no_state_and_reports_once_a_second(ros_domain: int) -> None:
    """Realtime: the regulator's clock is the wall clock, so it has no `state` subscription (one delivery
    fewer per period; `topics.GRAPH`: it reads state in lockstep only), and its /diagnostics come on its own
    1 s wall timer, not every control_rate_hz states: with no plant at all, pid's setpoints (stamped with
    the wall time, 100 Hz) are applied and reported once a second with the latency keys; `foreign_states`,
    `late_not_published` and `held_ticks_*` (lockstep only: nothing counts them here) are not reported."""
    from diagnostic_msgs.msg import DiagnosticArray

    from pam_ros.qos import STREAM_QOS

    rig = ScriptedRig("-p", "rig.timing.mode:=realtime")
    try:
        reports: list[tuple[float, dict[str, str]]] = []

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == "regulator":
                    reports.append((time.monotonic(), {kv.key: kv.value for kv in status.values}))

        rig.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, STREAM_QOS)
        state_readers = {i.node_name for i in rig.node.get_subscriptions_info_by_topic("/pam/state")}
        setpoint_readers = {i.node_name for i in rig.node.get_subscriptions_info_by_topic("/pam/pressure/setpoint")}
        assert "regulator" not in state_readers and "regulator" in setpoint_readers, (state_readers, setpoint_readers)
        rig.spin(1.2)  # the diagnostics subscription matched; a report without setpoints may come
        started = time.monotonic()
        while time.monotonic() - started < 3.6:
            rig.setpoint["pid"].publish(rig.messages.pressures_msg(time.time_ns(), ["muscle"], [5e4], "pid"))
            rig.spin(0.01)
        rig.spin(0.3)
        during = [(t, r) for t, r in reports if t > started + 1.05]  # a whole second of setpoints before each
        assert len(during) >= 2, reports
        gaps = [b - a for (a, _), (b, _) in itertools.pairwise(during)]
        assert all(0.6 < g < 1.6 for g in gaps), gaps  # once a second (wall), whatever the states
        for _, report in during:
            assert {"latency_ms_p50", "latency_ms_p99", "latency_ms_max"} <= set(report), report
            assert int(report["latency_samples"]) >= 30, report  # ~100 setpoints a second were sent
            assert float(report["latency_ms_p50"]) < 500.0, report
            assert report["active_controller"] == "pid", report
        # the watchdog's state at the report's instant: a 20 ms stall of this test process (stale_periods 1)
        # right before it reads `stale`, legitimately (loaded machine: 1 report of 3 runs, load 6.6)
        assert any(report["watchdog"] == "ok" for _, report in during), during
        lockstep_only = {"foreign_states", "late_not_published", "held_ticks_waited_for_controller"}
        lockstep_only.add("held_ticks_waited_in_vain")
        assert all(not lockstep_only & set(r) for _, r in reports), reports
        assert int(during[-1][1]["accepted"]) > int(during[0][1]["accepted"]) >= 30, during
        assert rig.applied and {source for _, source, _ in rig.applied} >= {"pid"}
    finally:
        rig.close()


@pytest.mark.graph
def test_a_reset_with_the_controller_dead_does_not_hold_up_the_plant(rig: ScriptedRig) -> None:
    """pid died after tick 4; an emergency stop, released, and a reset (by anyone: a stray may). The watchdog's
    age restarts only for an active controller heard in the last period: the safe pressure is published at
    once. Restarted at every reset, the tick after it would wait for a controller that is gone: nothing
    published for tick 9 until the plant's lockstep timeout moved it on (over DDS, a stray's stop + reset
    cycles with pid SIGKILLed: 82-132 ticks advance in the 0.6 s after each reset, against 147-277 without
    the restart, at lockstep_timeout_s 0.3 s)."""
    rig.drive(range(5))
    rig.tick(5)
    rig.tick(6, expect=6)
    rig.estop.publish(rig.Bool(data=True))
    rig.settle(7)  # tick 6's pressure is out: the stop is tick 7's
    rig.estop.publish(rig.Bool(data=False))
    rig.tick(7)
    rig.tick(8, expect=8)
    assert rig.call_reset().startswith("cleared: emergency stop")
    rig.tick(9)
    rig.spin()
    assert rig.per_tick().get(9) == [("watchdog", 0.0)], rig.per_tick()


@pytest.mark.graph
def test_a_late_command_for_a_closed_tick_cannot_double_the_slew_step(rig: ScriptedRig) -> None:
    """After the trip (6) pid is silent since state 6, so tick 7's hold is published at once; pid's answer
    to tick 7 then comes (on time for the own clock, tick 7 closed): a command for a closed tick is judged
    (watchdog, counters) but leaves the output as the plant has it, so tick 8 is one slew step, 30 kPa (taken,
    it would slew 0 -> 30 kPa unpublished and tick 8 on from there: 60 kPa one period after 0 Pa, twice slew x
    period)."""
    rig.drive(range(5))
    rig.tick(5)
    rig.tick(6, expect=6)
    rig.tick(7, expect=7)
    rig.send("pid", 7, 9e4)
    rig.tick(8)
    rig.send("pid", 8, 9e4, expect=8)
    ticks = rig.per_tick()
    assert ticks[7] == [("watchdog", 0.0)], ticks
    assert ticks[8] == [("pid", pytest.approx(3e4))], ticks  # one slew step, not two (6e4)
