"""Who drove a run (`pam_tools.run.control_share`), on synthetic state and applied sequences: no ROS."""

from __future__ import annotations

import argparse

import pytest

from pam_tools.cli import percent
from pam_tools.run.control_share import Applied, context_controllers, control_share, run_controllers

MS = 1_000_000  # ns


def lockstep(sources: list[str], period_ms: int = 10) -> tuple[list[int], list[int], list[Applied]]:
    """States at 0, 10, 20 ... ms and one applied pressure per tick, stamped with it (log time = stamp)."""
    stamps = [k * period_ms * MS for k in range(len(sources))]
    return stamps, stamps, [Applied(t, t, s) for t, s in zip(stamps, sources, strict=True)]


def test_every_tick_the_controllers_drove_is_100_percent() -> None:
    share = control_share(*lockstep(["pid"] * 200), controllers=["pid"])
    assert (share.ticks, share.controlled, share.controlled_pct) == (200, 200, 100.0)
    assert share.counts["watchdog"] == share.counts["emergency_stop"] == share.counts["fallback"] == 0
    assert share.startup_delay_s == 0.0
    assert share.verdict(["pid"], 99.0) is None


def test_steady_state_starts_at_the_first_controlled_tick() -> None:
    """Five watchdog ticks before the controller's first command are start-up, not steady state."""
    share = control_share(*lockstep(["watchdog"] * 5 + ["pid"] * 95), controllers=["pid"])
    assert (share.ticks, share.controlled_pct) == (95, 100.0)
    assert share.startup_delay_s == pytest.approx(0.050)  # 5 ticks of 10 ms, first state to first command
    assert share.first_controlled_log_ns == 50 * MS and share.first_state_log_ns == 0


def test_each_driver_is_counted_and_the_share_is_of_steady_state() -> None:
    sources = (
        ["held"] * 2 + ["pid"] * 60 + ["held"] + ["watchdog"] * 20 + ["pid_fallback"] * 10 + ["emergency_stop"] * 7
    )
    share = control_share(*lockstep(sources), controllers=["pid"], fallback="pid_fallback")
    assert share.ticks == 98
    assert dict(share.counts) == {
        "controlled": 60,
        "watchdog": 20,
        "held": 1,
        "emergency_stop": 7,
        "fallback": 10,
        "other": 0,
        "none": 0,
    }
    assert share.controlled_pct == pytest.approx(100 * 60 / 98)
    assert share.by_source == {"pid": 60, "held": 1, "watchdog": 20, "pid_fallback": 10, "emergency_stop": 7}
    assert share.verdict(["pid"], 99.0) == (
        "the controller pid drove 61.2 % of the 98 steady-state ticks "
        "(watchdog 20, held 1, emergency_stop 7, fallback 10): below 99 %"
    )
    assert share.verdict(["pid"], 61.2) is None  # 61.22 %
    assert share.verdict(["pid"], 0.0) is None


def test_standby_and_switch_targets_count_the_fallback_does_not() -> None:
    sources = ["pid"] * 40 + ["ctpid"] * 40 + ["pid_fallback"] * 20
    names = run_controllers("pid", ["ctpid", "pid_fallback"], ["ctpid@4.0"], fallback="pid_fallback")
    assert names == ["pid", "ctpid"]
    share = control_share(*lockstep(sources), controllers=names, fallback="pid_fallback")
    assert (share.controlled, share.counts["fallback"], share.controlled_pct) == (80, 20, 80.0)
    assert share.verdict(names, 99.0) == (
        "the controllers pid, ctpid drove 80.0 % of the 100 steady-state ticks "
        "(watchdog 0, held 0, emergency_stop 0, fallback 20): below 99 %"
    )


def test_a_run_whose_controller_never_drove_has_share_0_over_all_ticks() -> None:
    share = control_share(*lockstep(["watchdog"] * 30), controllers=["pid"])
    assert (share.ticks, share.controlled_pct, share.counts["watchdog"]) == (30, 0.0, 30)
    assert share.startup_delay_s is None and share.first_controlled_log_ns is None
    assert share.verdict(["pid"], 99.0) is not None and share.verdict(["pid"], 0.0) is None
    # no applied pressure at all: every tick has none
    empty = control_share([0, 10 * MS], [0, 10 * MS], [], controllers=["pid"])
    assert (empty.ticks, empty.counts["none"], empty.controlled_pct) == (2, 2, 0.0)
    assert "none 2" in empty.others()


def test_a_name_of_no_run_controller_is_other_unless_any_controller_counts() -> None:
    sources = ["pid"] * 50 + ["lqr"] * 50
    assert control_share(*lockstep(sources), controllers=["pid"]).counts["other"] == 50
    assert control_share(*lockstep(sources), controllers=None).controlled_pct == 100.0  # a bag without context


def test_realtime_a_tick_gets_what_was_stamped_before_it() -> None:
    """Realtime: the controller answers state k stamped k (applied at k+1); a watchdog pressure published
    between two states (its own wall stamp) drives the next tick even if the answer to the state before
    it comes later. Lockstep reading of the same sequence would credit the controller."""
    period = 10 * MS
    stamps = [k * period for k in range(10)]
    applied = [Applied(t, t + 2 * MS, "pid") for t in stamps]
    applied.insert(5, Applied(4 * period + 7 * MS, 4 * period + 7 * MS, "watchdog"))  # after pid(4)
    share = control_share(stamps, stamps, applied, controllers=["pid"], realtime=True)
    # tick 0 has nothing before it; ticks 1..9 get pid(k-1) except tick 5, which gets the watchdog
    assert share.ticks == 9
    assert (share.controlled, share.counts["watchdog"]) == (8, 1)
    assert share.startup_delay_s == pytest.approx(0.002)  # state 0 logged at 0, pid's answer at 2 ms
    assert control_share(stamps, stamps, applied, controllers=["pid"]).controlled == 10


def test_applied_out_of_stamp_order_is_matched_by_stamp() -> None:
    """A held tick is published after the next state, stamped with the tick it closes."""
    stamps, logs, applied = lockstep(["pid"] * 6)
    held = applied.pop(3)
    applied.append(Applied(held.stamp_ns, held.log_ns, "held"))
    share = control_share(stamps, logs, applied, controllers=["pid"])
    assert (share.controlled, share.counts["held"]) == (5, 1)


def test_context_gives_the_run_controllers_and_the_fallback() -> None:
    context = {
        "controller": "pid",
        "standby": "pid_fallback,ctpid",
        "switch_schedule": "ctpid@2.5",
        "run_parameters_json": {"selector.fallback": "pid_fallback"},
    }
    assert context_controllers(context) == (["pid", "ctpid"], "pid_fallback")
    assert context_controllers({}) == (None, "")
    assert context_controllers({"controller": "pid", "standby": "", "switch_schedule": ""}) == (["pid"], "")


@pytest.mark.parametrize("text", ["-1", "100.5", "nan", "inf", "1e3", "ninety", "", "1_0"])
def test_min_controlled_accepts_0_to_100_only(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        percent(text)


def test_min_controlled_values() -> None:
    assert [percent(t) for t in ("0", "99", "99.9", "100")] == [0.0, 99.0, 99.9, 100.0]
