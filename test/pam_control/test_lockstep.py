"""The regulator's timing protocol without DDS: which setpoint is judged when, which applied pressure goes out.

The rig is single_pam's: 100 Hz, stale_periods 1, safe 0 Pa, slew 3 MPa/s (30 kPa a period), `pid` active
and `pid_fallback` its fallback. The tests feed states and setpoints tick by tick, as the plant and the
controllers would, and read the decisions. test/test_held_ticks.py plays some of the same scripts over DDS
against the node.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.lockstep import (
    PENDING_MAX,
    Applied,
    Event,
    Late,
    Lockstep,
    Realtime,
    Refused,
    protocol,
)
from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_interfaces.rig import Limits, Watchdog

PERIOD_S = 0.01
PERIOD_NS = 10_000_000
STEP_PA = 3e4  # slew x period
LIMITS = Limits(
    pressure_min_pa=0.0,
    pressure_max_pa=6e5,
    pressure_slew_pa_per_s=3e6,
    safe_pressure_pa=0.0,
    output_min=(-0.01,),
    output_max=(0.1,),
)


def brief(events: list[Event]) -> list[tuple]:
    """Events as comparable tuples, ticks as numbers: (kind, name or source, tick, Pa or reason)."""
    out: list[tuple] = []
    for e in events:
        if isinstance(e, Applied):
            out.append(("applied", e.source, e.stamp_ns / PERIOD_NS, float(e.pressures[0])))
        elif isinstance(e, Refused):
            out.append(("refused", e.name, e.stamp_s / PERIOD_S, e.decision))
        elif isinstance(e, Late):
            out.append(("late", e.name, e.stamp_s / PERIOD_S))
        else:
            out.append(("switched", e.active, e.t_s / PERIOD_S))
    return out


def core(latch: bool = False, fallback: str = "pid_fallback") -> tuple[PressureRegulator, Selector]:
    regulator = PressureRegulator(LIMITS, Watchdog(stale_periods=1, latch=latch), 1, PERIOD_S)
    selector = Selector(active="pid", fallback=fallback, stale_after_s=PERIOD_S, known=frozenset({"pid_fallback"}))
    return regulator, selector


class Script:
    """A lockstep regulator fed tick by tick; every applied pressure kept as (tick, source, Pa)."""

    def __init__(self, latch: bool = False, fallback: str = "pid_fallback") -> None:
        regulator, selector = core(latch, fallback)
        self.lock = Lockstep(regulator, selector, PERIOD_S)
        self.applied: list[tuple[int, str, float]] = []
        self.events: list[Event] = []

    def _take(self, events: list[Event]) -> list[Event]:
        for event in events:
            if isinstance(event, Applied):
                assert event.stamp_ns % PERIOD_NS == 0, event
                self.applied.append((event.stamp_ns // PERIOD_NS, event.source, float(event.pressures[0])))
        self.events += events
        return events

    def tick(self, k: int) -> list[Event]:
        return self._take(self.lock.state(k * PERIOD_NS))

    def send(self, name: str, k: int, pa: float) -> list[Event]:
        return self._take(self.lock.setpoint(name, np.array([pa]), k * PERIOD_NS))

    def stop(self) -> Applied:
        applied = self.lock.stop("test")
        self._take([applied])
        return applied

    def drive(self, ticks: range) -> None:
        """Healthy ticks: state k, the fallback's setpoint (standby), pid's."""
        for k in ticks:
            self.tick(k)
            self.send("pid_fallback", k, 1e4 * k)
            self.send("pid", k, 1e4 * k)

    def per_tick(self) -> dict[int, list[tuple[str, float]]]:
        ticks: dict[int, list[tuple[str, float]]] = {}
        for k, source, pa in self.applied:
            ticks.setdefault(k, []).append((source, pa))
        return ticks


def test_in_order_ticks_get_one_applied_each_from_the_active_controller() -> None:
    s = Script()
    s.drive(range(10))
    assert s.per_tick() == {k: [("pid", 1e4 * k)] for k in range(10)}
    assert s.lock.standby == 10  # the fallback's, every tick
    assert s.lock.now_s() == pytest.approx(0.09) and s.lock.served_ns == 9 * PERIOD_NS


def test_a_setpoint_ahead_of_its_state_waits_for_it() -> None:
    s = Script()
    s.drive(range(3))
    assert s.send("pid", 3, 3e4) == []  # overtook state 3: pending, judged on that tick
    assert s.lock.pending == 1 and 3 not in s.per_tick()
    events = s.tick(3)
    assert [(e.stamp_ns, e.source) for e in events if isinstance(e, Applied)] == [(3 * PERIOD_NS, "pid")]
    assert s.lock.pending == 0 and s.per_tick()[3] == [("pid", 3e4)]


def test_a_setpoint_two_ticks_ahead_is_refused_as_future() -> None:
    s = Script()
    s.drive(range(3))
    assert brief(s.send("pid", 5, 5e4)) == [("refused", "pid", 5.0, "future")] and s.lock.pending == 0


def test_out_of_order_and_duplicate_setpoints_are_refused_and_never_published() -> None:
    s = Script()
    s.drive(range(4))
    assert brief(s.send("pid", 3, 9e4)) == [("refused", "pid", 3.0, "out_of_order")]  # a duplicate
    assert brief(s.send("pid", 2, 9e4)) == [("refused", "pid", 2.0, "out_of_order")]  # an older one
    assert s.per_tick()[3] == [("pid", 3e4)] and s.lock.regulator.counters.rejected_out_of_order == 2


def test_a_missed_tick_is_closed_held_and_a_late_answer_is_judged_not_published() -> None:
    """pid misses tick 5 (the plant moved on): 5 is held at 40 kPa, 6 the watchdog's trip; pid's answers
    to 5 and 6 come after their ticks closed: accepted (the watchdog's age), not published, and they leave
    the output at the plant's 0 Pa, so tick 7 is one slew step up. A stop after tick 8's pressure was out
    is stamped tick 9."""
    s = Script()
    s.drive(range(5))
    assert s.tick(5) == []
    s.tick(6)
    assert brief(s.send("pid", 5, 5e4)) == [("late", "pid", 5.0)]
    assert brief(s.send("pid", 6, 6e4)) == [("late", "pid", 6.0)]
    for k in (7, 8):
        s.tick(k)
        s.send("pid", k, 1e4 * k)
    assert s.stop().stamp_ns == 9 * PERIOD_NS
    ticks = s.per_tick()
    assert ticks[5] == [("held", 4e4)] and ticks[6] == [("watchdog", 0.0)]
    assert ticks[7] == [("pid", STEP_PA)] and ticks[8] == [("pid", pytest.approx(2 * STEP_PA))]
    assert ticks[9] == [("emergency_stop", 0.0)]
    assert all(len(v) == 1 for v in ticks.values())
    assert s.lock.late == 2 and s.lock.regulator.latched is not None


def test_a_stop_before_the_ticks_pressure_is_out_is_that_ticks() -> None:
    s = Script()
    s.drive(range(3))
    s.tick(3)
    assert s.stop().stamp_ns == 3 * PERIOD_NS  # tick 3 had no pressure yet: the stop is its command
    assert brief(s.send("pid", 3, 3e4)) == [("refused", "pid", 3.0, "latched")]  # closed: no second one
    assert s.per_tick()[3] == [("emergency_stop", 0.0)]


def test_a_controller_that_never_answers_gets_held_then_the_watchdog_each_tick_once() -> None:
    s = Script()
    for k in range(8):
        s.tick(k)
    ticks = s.per_tick()
    assert ticks == {0: [("held", 0.0)], 1: [("held", 0.0)], **{k: [("watchdog", 0.0)] for k in range(2, 8)}}
    assert s.lock.regulator.counters.stale_events == 1 and s.lock.waited_for_controller == 0


@pytest.mark.parametrize(("pressures", "decision"), [([math.nan], "nonfinite"), ([1e4, 2e4], "wrong_length")])
def test_a_bad_setpoint_of_the_tick_served_closes_it_held(pressures: list[float], decision: str) -> None:
    """A bad command for the tick being served: the held pressure for it at once, so the plant need not wait
    for its lockstep timeout."""
    s = Script()
    s.drive(range(3))
    s.tick(3)
    events = s.lock.setpoint("pid", np.array(pressures), 3 * PERIOD_NS)
    assert brief(events) == [("refused", "pid", 3.0, decision), ("applied", "held", 3.0, 2e4)]


def test_a_bad_setpoint_of_a_closed_tick_closes_nothing_again() -> None:
    s = Script()
    s.drive(range(3))
    s.tick(3)
    s.tick(4)  # pid missed 3 (held) and 4 tripped the watchdog
    assert brief(s.send("pid", 4, math.inf)) == [("refused", "pid", 4.0, "nonfinite")]
    assert s.per_tick()[3] == [("held", 2e4)] and s.per_tick()[4] == [("watchdog", 0.0)]


@pytest.mark.parametrize(
    ("stamp_ns", "decision"),
    [
        (-PERIOD_NS, "too_old"),
        (-(2**63), "too_old"),
        (2**63 - 1, "future"),
        (3_600 * 10**9, "future"),
    ],
)
def test_garbage_stamps_are_refused_and_close_nothing(stamp_ns: int, decision: str) -> None:
    s = Script()
    s.drive(range(3))
    s.tick(3)
    refused = brief(s.lock.setpoint("pid", np.array([5e4]), stamp_ns))
    assert refused == [("refused", "pid", pytest.approx(stamp_ns / PERIOD_NS), decision)]
    assert 3 not in s.per_tick() and s.lock.pending == 0
    s.send("pid", 3, 3e4)
    assert s.per_tick()[3] == [("pid", 3e4)]  # the real command still gets in


def test_a_nan_stamp_is_refused_and_a_state_must_be_integer_ns() -> None:
    s = Script()
    s.drive(range(2))
    events = s.lock.setpoint("pid", np.array([5e4]), math.nan)  # type: ignore[arg-type]
    assert [(type(e), getattr(e, "decision", "")) for e in events] == [(Refused, "future")]
    with pytest.raises(ValueError, match="lockstep: a state's stamp must be integer ns, got nan"):
        s.lock.state(math.nan)  # type: ignore[arg-type]


def test_a_repeated_or_older_state_moves_nothing() -> None:
    s = Script()
    s.drive(range(5))
    s.tick(5)  # pid misses 5 ...
    for k in (5, 3):
        assert s.tick(k) == []  # ... a repeat of 5 or an old 3 neither closes 5 nor trips the watchdog
    assert s.lock.old_states == 2 and s.lock.now_s() == pytest.approx(0.05)
    s.send("pid", 5, 5e4)
    assert s.per_tick()[5] == [("pid", 5e4)]


def test_pending_setpoints_are_bounded() -> None:
    s = Script()
    s.drive(range(2))
    for _ in range(PENDING_MAX + 3):
        s.send("pid_fallback", 2, 2e4)
    assert s.lock.pending == PENDING_MAX and s.lock.pending_dropped == 3
    s.tick(2)
    assert s.lock.pending == 0 and s.lock.standby == 2 + PENDING_MAX


def test_a_scheduled_switch_hands_the_ticks_to_the_other_controller() -> None:
    """`pid_fallback@0.03`: from tick 3 its setpoints drive (slewed from pid's 20 kPa), pid's are standby."""
    s = Script(fallback="")
    s.lock.selector.request("pid_fallback@0.03", 0.0)
    for k in range(6):
        events = s.tick(k)
        assert (("switched", "pid_fallback", 3.0) in brief(events)) == (k == 3)
        s.send("pid_fallback", k, 1e5)
        s.send("pid", k, 1e4 * k)
    ticks = s.per_tick()
    assert ticks == {
        0: [("pid", 0.0)],
        1: [("pid", 1e4)],
        2: [("pid", 2e4)],
        3: [("pid_fallback", 5e4)],
        4: [("pid_fallback", 8e4)],
        5: [("pid_fallback", 1e5)],
    }
    assert s.lock.standby == 6


def test_a_live_fallback_takes_over_with_no_safe_tick_between() -> None:
    """pid dies after tick 4; the fallback answers every tick: 5 held, the fallback from 6 on. It dies after 8:
    watched from its last setpoint, 9 is held and 10 safe."""
    s = Script()
    s.drive(range(5))
    for k in range(5, 9):
        events = s.tick(k)
        assert (("switched", "pid_fallback", 6.0) in brief(events)) == (k == 6)
        s.send("pid_fallback", k, 4e4 + 1e3 * k)
    for k in range(9, 12):
        s.tick(k)
    ticks = s.per_tick()
    assert ticks[5] == [("held", 4e4)]
    assert ticks[6] == [("pid_fallback", 4.6e4)] and ticks[8] == [("pid_fallback", 4.8e4)]
    assert ticks[9] == [("held", 4.8e4)] and ticks[10] == [("watchdog", 0.0)]
    assert all(len(v) == 1 for v in ticks.values())


@pytest.mark.parametrize("garbage", ["nan", "future"])
def test_a_fallback_sending_refused_setpoints_does_not_delay_the_safe_pressure(garbage: str) -> None:
    s = Script()
    s.drive(range(5))
    for k in range(5, 10):
        s.tick(k)
        if garbage == "nan":
            s.send("pid_fallback", k, math.nan)
        else:
            s.send("pid_fallback", k + 360_000, 5e4)
    ticks = s.per_tick()
    assert ticks[5] == [("held", 4e4)]
    assert all(ticks[k] == [("watchdog", 0.0)] for k in range(6, 10))


def test_a_controller_answering_old_ticks_after_a_trip_is_waited_for() -> None:
    s = Script()
    s.drive(range(5))
    for k in (5, 6, 7, 8):
        s.tick(k)
    s.send("pid", 5, 5e4)  # too old at tick 8: refused, but pid is answering
    s.send("pid", 6, 6e4)
    assert s.tick(9) == [] and s.lock.waited_for_controller == 1  # waited: nothing for tick 9 yet
    s.send("pid", 9, 9e4)
    s.tick(10)
    s.send("pid", 10, 1e5)
    ticks = s.per_tick()
    assert ticks[5] == [("held", 4e4)] and all(ticks[k] == [("watchdog", 0.0)] for k in (6, 7, 8))
    assert ticks[9] == [("pid", STEP_PA)] and ticks[10] == [("pid", 2 * STEP_PA)]
    assert s.lock.waits_in_vain == 0


def test_a_controller_answering_only_too_old_ticks_is_waited_for_once() -> None:
    s = Script()
    s.drive(range(5))
    s.tick(5)
    s.tick(6)
    at_once = []
    for k in range(7, 12):
        s.send("pid", k - 4, 5e4)  # the answer to an old tick, refused as too old
        s.tick(k)
        at_once.append(k in s.per_tick())
    ticks = s.per_tick()
    assert at_once == [False, True, True, True, True]
    assert all(ticks[k] == [("watchdog", 0.0)] for k in range(6, 12))
    assert (s.lock.waited_for_controller, s.lock.waits_in_vain) == (1, 1)
    assert brief(s.send("pid", 11, 9e4)) == [("late", "pid", 11.0)]  # accepted: pid is worth a wait again
    assert s.tick(12) == []
    s.send("pid", 12, 9e4)
    assert s.per_tick()[12] == [("pid", STEP_PA)]


def test_a_reset_restarts_the_watchdog_only_for_a_live_controller() -> None:
    dead = Script()
    dead.drive(range(5))
    for k in (5, 6):
        dead.tick(k)
    dead.stop()
    dead.tick(7)
    dead.tick(8)
    assert dead.lock.reset() is not None and dead.lock.regulator.latched is None
    dead.tick(9)
    assert dead.per_tick()[9] == [("watchdog", 0.0)]  # pid is gone: the hold at once, no wait

    live = Script()
    live.drive(range(5))
    live.stop()  # tick 4's pressure was out: the stop is tick 5's
    live.tick(5)
    live.send("pid", 5, 5e4)  # refused (latched), but heard
    assert live.lock.reset() is not None
    assert live.tick(6) == []  # the watchdog restarted at 5: tick 6 waits for pid's command
    live.send("pid", 6, 6e4)
    assert live.per_tick()[5] == [("emergency_stop", 0.0)] and live.per_tick()[6] == [("pid", STEP_PA)]


def test_a_latched_stale_trip_is_labelled_watchdog() -> None:
    s = Script(latch=True)
    s.drive(range(3))
    for k in (3, 4, 5):
        s.tick(k)
    assert s.lock.regulator.latched == "stale setpoints (latched)" and s.lock.hold_source() == "watchdog"
    assert s.per_tick()[4] == [("watchdog", 0.0)]


def test_realtime_judges_on_arrival_and_holds_on_its_timer() -> None:
    regulator, selector = core()
    wall = [100.0]
    rt = Realtime(regulator, selector, wall_s=lambda: wall[0])
    assert brief(rt.setpoint("pid", np.array([2e4]), 99_990_000_000)) == [("applied", "pid", 9999.0, 2e4)]
    assert rt.watch() == []
    wall[0] = 100.025  # 2.5 periods without a command
    held = rt.watch()
    assert len(held) == 1 and isinstance(held[0], Applied)
    assert (held[0].stamp_ns, held[0].source, held[0].pressures[0]) == (100_025_000_000, "watchdog", 0.0)
    stop = rt.stop("test")
    assert (stop.stamp_ns, stop.source) == (100_025_000_000, "emergency_stop")
    latched = rt.setpoint("pid", np.array([3e4]), 100_025_000_000, now_s=100.025)
    assert brief(latched) == [("refused", "pid", pytest.approx(10002.5), "latched")]  # realtime: no hold
    assert rt.reset() == "emergency stop (test, t=100.025 s)"
    assert brief(rt.watch()) == [("applied", "watchdog", pytest.approx(10002.5), 0.0)]  # no restart: holds on


def test_the_protocol_of_each_timing_mode() -> None:
    regulator, selector = core()
    assert isinstance(protocol(True, regulator, selector, PERIOD_S), Lockstep)
    assert isinstance(protocol(False, regulator, selector, PERIOD_S), Realtime)
