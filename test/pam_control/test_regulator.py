"""The regulator core: no applied pressure outside the limits or the slew, whatever comes in; every
test on both kernel paths (its functions as plain Python on lists, and compiled on arrays)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pam_control.compiled import kernel_override
from pam_control.regulator import PressureRegulator
from pam_interfaces.rig import Limits, Watchdog

LIMITS = Limits(
    pressure_min_pa=0.0,
    pressure_max_pa=6e5,
    pressure_slew_pa_per_s=3e6,
    safe_pressure_pa=0.0,
    output_min=(-0.01,),
    output_max=(0.1,),
)
PERIOD = 0.01


@pytest.fixture(scope="module", params=["python", "numba"], autouse=True)
def kernel_path_of_the_regulators(request: pytest.FixtureRequest):
    """The regulators the module's tests build take this path (`PressureRegulator.compiled`)."""
    with kernel_override(request.param):
        yield request.param


def test_the_regulator_takes_the_kernel_path_it_was_built_on(kernel_path_of_the_regulators: str) -> None:
    regulator = PressureRegulator(LIMITS, Watchdog(stale_periods=2), 1, PERIOD)
    assert regulator.compiled == (kernel_path_of_the_regulators == "numba")


setpoints = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e7, max_value=1e7),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 1e12, 6e5, 0.0]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(setpoints, st.integers(min_value=1, max_value=3)), min_size=1, max_size=80))
def test_applied_never_leaves_limits_or_slew(stream: list[tuple[float, int]]) -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1000), chambers=1, period_s=PERIOD)
    t, last, last_change_t = 0.0, reg.applied.copy(), -PERIOD
    for value, gap in stream:
        t += gap * PERIOD
        applied = reg.apply(np.array([value]), t)
        assert np.all(np.isfinite(applied))
        assert 0.0 <= applied[0] <= 6e5
        assert abs(applied[0] - last[0]) <= 3e6 * (t - last_change_t) + 1e-6
        if math.isfinite(value):  # accepted: the slew budget restarts from here
            last_change_t = t
        last = applied


def test_nonfinite_setpoint_is_rejected_and_counted() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=5), chambers=1, period_s=PERIOD)
    reg.apply(np.array([2e4]), 0.01)
    held = reg.apply(np.array([math.nan]), 0.02)
    assert held[0] == 2e4
    assert reg.counters.rejected_nonfinite == 1
    assert reg.apply(np.array([1.0, 2.0]), 0.03)[0] == 2e4  # wrong length: rejected too, counted apart
    assert (reg.counters.rejected_nonfinite, reg.counters.rejected_wrong_length) == (1, 1)
    assert reg.decision == "wrong_length"


def test_watchdog_fails_safe_after_stale_periods_and_recovers() -> None:
    limits = Limits(
        pressure_min_pa=0.0,
        pressure_max_pa=6e5,
        pressure_slew_pa_per_s=1e9,
        safe_pressure_pa=1e5,
        output_min=(0.0,),
        output_max=(1.0,),
    )
    reg = PressureRegulator(limits, Watchdog(stale_periods=3, stale_action="safe"), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([4e5]), 0.0)
    for k in range(1, 4):  # 3 periods without a setpoint: still trusted
        assert not reg.check_stale(k * PERIOD)
        assert reg.applied[0] == 4e5
    assert reg.check_stale(4 * PERIOD)  # the 4th: stale, safe pressure at once
    assert reg.applied[0] == 1e5
    assert reg.counters.stale_events == 1
    reg.apply(np.array([3e5]), 5 * PERIOD)
    assert not reg.stale
    assert reg.applied[0] == 3e5


def test_hold_action_keeps_last_pressure() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1, stale_action="hold"), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([2e4]), 0.0)
    assert reg.check_stale(0.05)
    assert reg.applied[0] == 2e4


def test_clamp_counts() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=5), chambers=1, period_s=1.0)
    assert reg.apply(np.array([9e5]), 1.0)[0] == 6e5
    assert reg.apply(np.array([-5.0]), 2.0)[0] == 0.0
    assert reg.counters.clipped == 2


def test_emergency_stop_latches_until_reset() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=5), chambers=1, period_s=PERIOD)
    reg.apply(np.array([2e4]), 0.01)
    assert reg.emergency_stop(0.02)[0] == 0.0
    assert reg.apply(np.array([3e4]), 0.03)[0] == 0.0  # ignored while latched
    assert reg.check_stale(0.04)
    assert reg.counters.rejected_latched == 1
    assert reg.reset() == "emergency stop"
    assert reg.apply(np.array([3e4]), 0.05)[0] == pytest.approx(3e4)  # slew budget of one period


def test_a_stop_while_latched_keeps_the_first_reason_and_counts_the_later_ones() -> None:
    """The first stop made the rig safe: a later one (a stray's flood of stops) does not overwrite it."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1, latch=True), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    assert reg.check_stale(0.05) and reg.latched == "stale setpoints (latched)"
    for k in range(3):
        assert reg.emergency_stop(0.06 + k * PERIOD, f"emergency stop (topic, {k})")[0] == 0.0
    assert reg.latched == "stale setpoints (latched)"
    summary = "stale setpoints (latched); then 3 more stops, the last: emergency stop (topic, 2)"
    assert reg.latched_summary() == summary
    assert reg.reset() == summary and reg.latched is None and reg.latched_summary() is None
    reg.emergency_stop(0.2, "emergency stop (service)")
    assert reg.reset() == "emergency stop (service)"  # the count starts again with each latch


def test_latching_watchdog_needs_a_reset() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1, latch=True), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([2e4]), 0.0)
    assert reg.check_stale(0.05)
    assert reg.latched is not None
    assert reg.apply(np.array([2e4]), 0.06)[0] == 0.0  # fresh setpoints do not clear it
    reg.reset()
    assert reg.apply(np.array([2e4]), 0.07)[0] == pytest.approx(2e4)


def test_future_stamp_is_rejected_and_does_not_lock_out_later_setpoints() -> None:
    """CFTOC rig numbers: one setpoint of 600 kPa stamped an hour ahead."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    for k in range(1, 6):  # 0 -> 128 kPa in 30 kPa steps
        reg.apply(np.array([1.28e5]), k * PERIOD, now_s=k * PERIOD)
    assert reg.applied[0] == 1.28e5
    assert reg.apply(np.array([6e5]), 3600.0, now_s=0.055)[0] == 1.28e5
    assert reg.decision == "future" and reg.counters.rejected_future == 1
    # the real controller's next setpoint is taken, slewed per own period
    assert reg.apply(np.array([1.4e5]), 0.06, now_s=0.06)[0] == pytest.approx(1.4e5)
    assert reg.decision == "accepted"
    assert not reg.check_stale(0.07)  # the watchdog is not fooled either: fresh since 0.06
    assert reg.check_stale(0.0701)


def test_a_stamp_at_most_one_period_ahead_is_taken_but_bounded_by_own_time() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.apply(np.array([0.0]), 1.0, now_s=1.0)
    assert reg.apply(np.array([6e5]), 1.0 + PERIOD, now_s=1.0 + PERIOD)[0] == pytest.approx(3e4)
    # an hour-long stamp gap does not widen the slew: 0.002 s of own time -> 6 kPa
    assert reg.apply(np.array([6e5]), 1.0 + 2 * PERIOD, now_s=1.0 + PERIOD + 0.002)[0] == pytest.approx(3.6e4)


def test_forged_stamps_cannot_beat_the_slew_limit() -> None:
    """Finding 2: 0 / 600 kPa alternating, each stamped 0.2 s after the previous, one per 10 ms."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    previous, stamp = reg.applied[0], 0.0
    for k in range(200):
        now = k * PERIOD
        stamp = max(stamp + 0.2, now) if k % 7 else now  # mostly forged, sometimes plausible
        applied = reg.apply(np.array([6e5 if k % 2 else 0.0]), stamp, now_s=now)[0]
        assert abs(applied - previous) <= 3e6 * PERIOD + 1e-6
        previous = applied
    assert reg.counters.rejected_future > 150


def test_too_old_and_duplicate_stamps_are_rejected() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.apply(np.array([1e4]), 5.0, now_s=5.0)
    assert reg.apply(np.array([2e4]), 5.0 - 2 * PERIOD, now_s=5.001)[0] == 1e4
    assert reg.decision == "too_old"
    assert reg.apply(np.array([2e4]), 5.0, now_s=5.001)[0] == 1e4
    assert reg.decision == "out_of_order"
    assert reg.counters.rejected_too_old == 1 and reg.counters.rejected_out_of_order == 1


def test_watchdog_trips_on_own_clock_whatever_the_stamps() -> None:
    """Setpoints stamped in the future cannot keep the watchdog quiet (its age is from acceptance)."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([3e4]), 0.0 + PERIOD, now_s=0.0)  # one period ahead: accepted, fresh since 0.0
    assert not reg.check_stale(PERIOD)
    assert reg.check_stale(2 * PERIOD + 1e-6)  # 2 periods after the last good command: safe
    assert reg.applied[0] == 0.0


def test_hand_over_to_a_live_fallback_restarts_the_watchdog_age_but_never_extends_it_past_two_periods() -> None:
    """The active controller's last command at 1.00 s; the fallback, heard at 1.01 s, takes over at
    1.02 s: no trip at 1.02 s (the fallback is 1 period old), the safe pressure at 1.03 s if it is
    silent from then on (2 periods after the fallback's last); a stale or future `heard` adds nothing."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.check_stale(0.99)
    reg.apply(np.array([3e4]), 1.0, now_s=1.0)
    assert not reg.check_stale(1.01)
    reg.hand_over(1.01, now_s=1.02)
    assert not reg.check_stale(1.02)
    assert reg.check_stale(1.03) and reg.applied[0] == 0.0
    late = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    late.apply(np.array([3e4]), 1.0, now_s=1.0)
    late.hand_over(0.95, now_s=1.02)  # a fallback older than the last command: the age stays
    late.hand_over(9.0, now_s=1.02)  # never from the future: fresh at most since now
    assert not late.check_stale(1.03) and late.check_stale(1.04)


def test_burst_within_a_period_shares_one_slew_budget() -> None:
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.apply(np.array([0.0]), 1.0, now_s=1.0)
    for i in range(1, 11):  # ten setpoints in one period, stamps 1 ms apart
        reg.apply(np.array([6e5]), 1.0 + i * 1e-3, now_s=1.0 + i * 1e-3)
    assert reg.applied[0] == pytest.approx(3e4)


def test_wall_clock_epochs_get_no_wider_window() -> None:
    """Realtime stamps are ~1.8e9 s: the future limit is still one period (+1 us), not a relative slack."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    now = 1.797e9
    assert reg.admit(now + PERIOD + 1e-5, now) == "future"
    assert reg.admit(now + 0.2, now) == "future"
    assert reg.admit(now - PERIOD - 1e-5, now) == "too_old"
    assert reg.admit(now + PERIOD / 2, now) is None


@pytest.mark.parametrize("rig", ["single_pam", "ankle", "dual_pam_arm", "cylinder_force", "single_pam_horizontal"])
def test_each_shipped_rig_is_safe_two_periods_after_its_last_command(rig: str) -> None:
    """The rig's own limits and stale_periods: commands every tick, then none; ticks until the safe pressure."""
    from pam_interfaces.rig import read_rig_file, rig_section

    from ..conftest import CONFIG

    config = rig_section(read_rig_file(CONFIG / f"{rig}.yaml"))
    period = config.timing.period_s
    chambers = len(config.chambers)
    reg = PressureRegulator(config.limits, config.watchdog, chambers, period)
    period_ns = round(period * 1e9)
    last_command = 50
    for k in range(last_command + 1):
        t = k * period_ns / 1e9
        assert not reg.check_stale(t)
        reg.apply(np.full(chambers, 0.5 * config.limits.pressure_max_pa), t, now_s=t)
    k = last_command
    while not reg.check_stale((k := k + 1) * period_ns / 1e9):
        assert k < last_command + 100
    assert k - last_command == 2
    assert np.all(reg.applied == config.limits.safe_pressure_pa)


def test_checking_every_half_period_trips_at_one_and_a_half_periods() -> None:
    """Realtime: checks every T/2, trip age 1.5 T, so the safe pressure still comes within 2 periods."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD, check_period_s=PERIOD / 2)
    reg.check_stale(0.0)
    reg.apply(np.array([3e4]), 0.0, now_s=0.0)
    assert not reg.check_stale(0.0149)  # a command 4.9 ms late: no trip
    assert reg.check_stale(0.0151)
    assert reg.applied[0] == 0.0


def test_out_of_window_judges_a_stamp_against_the_own_clock_only() -> None:
    """What a standby's setpoint must pass to count as heard for a hand-over: the stamp window, not the order
    of another sender's stamps (the active controller's of the same tick may have come first)."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.apply(np.array([3e4]), 1.0, now_s=1.0)
    assert reg.out_of_window(1.0, now_s=1.0) is None and reg.admit(1.0, now_s=1.0) == "out_of_order"
    assert reg.out_of_window(1.0 + PERIOD, now_s=1.0) is None
    assert reg.out_of_window(1.0 + 2 * PERIOD, now_s=1.0) == "future"
    assert reg.out_of_window(float("nan"), now_s=1.0) == "future"
    assert reg.out_of_window(1.0 - PERIOD, now_s=1.0) is None
    assert reg.out_of_window(1.0 - 2 * PERIOD, now_s=1.0) == "too_old"


def test_a_cleared_stop_restarts_the_watchdog_age_and_a_reset_of_nothing_does_not() -> None:
    """Lockstep after a reset: the first tick waits for the controller (no trip at once), a dead
    controller still trips stale_periods + 1 periods after the reset, and resets with nothing latched
    (a stray calling the service every tick) never postpone the watchdog."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=2), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([2e4]), 0.0, now_s=0.0)
    reg.emergency_stop(0.01)
    for k in range(2, 10):  # latched for 8 ticks: no command can be accepted
        assert reg.apply(np.array([2e4]), k * PERIOD, now_s=k * PERIOD)[0] == 0.0
        assert reg.check_stale(k * PERIOD)
    assert reg.reset(9 * PERIOD) == "emergency stop" and not reg.stale
    assert not reg.check_stale(10 * PERIOD)  # the controller's answer to tick 10 is still to come
    assert reg.apply(np.array([2e4]), 10 * PERIOD, now_s=10 * PERIOD)[0] == pytest.approx(2e4)
    assert [reg.check_stale(k * PERIOD) for k in range(11, 14)] == [False, False, True]  # dead after tick 10
    assert reg.applied[0] == 0.0
    # nothing latched: a reset is no sign of a live controller
    reg2 = PressureRegulator(LIMITS, Watchdog(stale_periods=2), chambers=1, period_s=PERIOD)
    reg2.check_stale(0.0)
    reg2.apply(np.array([2e4]), 0.0, now_s=0.0)
    for k in range(1, 4):
        assert reg2.reset(k * PERIOD) is None
        assert reg2.check_stale(k * PERIOD) == (k == 3)


def test_a_command_for_a_closed_tick_is_judged_but_leaves_the_output() -> None:
    """Lockstep: the tick's pressure is out (the watchdog's 0 Pa); a command for it is accepted (watchdog
    age, stamp order) but the output stays 0 Pa, so the next command is one slew step from what the plant
    has (not 30 kPa taken unseen, then 60 kPa one period after 0 Pa)."""
    reg = PressureRegulator(LIMITS, Watchdog(stale_periods=1), chambers=1, period_s=PERIOD)
    reg.check_stale(0.0)
    reg.apply(np.array([0.0]), 0.0, now_s=0.0)
    assert reg.check_stale(2 * PERIOD) and reg.check_stale(3 * PERIOD)  # stale: 0 Pa since 2 periods
    step = LIMITS.pressure_slew_pa_per_s * PERIOD
    assert reg.apply_closed(np.array([9e4]), 3 * PERIOD, now_s=3 * PERIOD)[0] == 0.0
    assert reg.decision == "accepted" and not reg.stale and reg.applied[0] == 0.0
    assert not reg.check_stale(4 * PERIOD)
    assert reg.apply(np.array([9e4]), 4 * PERIOD, now_s=4 * PERIOD)[0] == pytest.approx(step)
    assert reg.apply_closed(np.array([9e4]), 4 * PERIOD, now_s=4 * PERIOD)[0] == pytest.approx(step)
    assert reg.decision == "out_of_order"  # refused as apply would: the output stays
