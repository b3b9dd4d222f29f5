"""The selector: one controller through, scheduled switches, fallback on a stale controller."""

from __future__ import annotations

import pytest

from pam_control.selector import Selector


def test_only_the_active_controller_passes() -> None:
    sel = Selector(active="pid")
    assert sel.accepts("pid", 0.0)
    assert not sel.accepts("computed_torque_pid", 0.0)


def test_scheduled_switch_happens_on_the_first_tick_at_or_after_its_time() -> None:
    sel = Selector(active="pid", known=frozenset({"computed_torque_pid"}))
    sel.request("computed_torque_pid@0.05", now_s=0.0)
    assert not sel.tick(0.04)
    assert sel.tick(0.06)
    assert sel.active == "computed_torque_pid"
    assert sel.switches == [(0.06, "computed_torque_pid")]


def test_fallback_takes_over_a_stale_controller() -> None:
    sel = Selector(active="computed_torque_pid", fallback="pid", stale_after_s=0.05)
    for k in range(5):
        t = k * 0.01
        sel.accepts("computed_torque_pid", t)
        sel.accepts("pid", t)
        assert not sel.tick(t + 0.01)
    for k in range(5, 12):  # computed_torque_pid dies, pid keeps publishing
        sel.accepts("pid", k * 0.01)
        sel.tick(k * 0.01 + 0.01)
    assert sel.active == "pid"


def test_malformed_request_is_refused() -> None:
    with pytest.raises(ValueError, match="names no controller"):
        Selector(active="pid").request("@3", 0.0)


def test_fallback_does_not_take_over_at_start_when_the_active_is_late() -> None:
    """At the first tick the fallback's setpoint may arrive before the active's: no switch."""
    sel = Selector(active="computed_torque_pid", fallback="pid", stale_after_s=0.05)
    sel.accepts("pid", 0.0)
    assert not sel.tick(0.0)
    sel.accepts("computed_torque_pid", 0.0)
    assert not sel.tick(0.01)
    assert sel.active == "computed_torque_pid"


@pytest.mark.parametrize(
    "request_text, why",
    [
        ("rogue", "not a controller of this run"),
        ("computed_torque_pid@nan", "finite"),
        ("computed_torque_pid@inf", "finite"),
        ("computed_torque_pid@-1", ">= 0"),
        ("computed_torque_pid@soon", "not a time"),
        ("x" * 1_000_000, "characters"),
    ],
)
def test_only_known_controllers_at_sane_times_are_queued(request_text: str, why: str) -> None:
    """Unknown names, NaN/inf/negative times and huge strings are refused; nothing is queued."""
    sel = Selector(active="pid", known=frozenset({"computed_torque_pid"}))
    with pytest.raises(ValueError, match=why):
        sel.request(request_text, 0.0)
    assert sel.pending == []
    sel.request("computed_torque_pid@0.02", 0.0)  # a later good request still switches
    assert sel.tick(0.02) and sel.active == "computed_torque_pid"


def test_unknown_sources_neither_pass_nor_are_remembered() -> None:
    sel = Selector(active="pid", fallback="computed_torque_pid")
    for k in range(1000):
        assert not sel.accepts(f"rogue{k}", 0.0)
    assert set(sel.last_seen_s) == set()
    assert sel.known == frozenset({"pid", "computed_torque_pid"})


def test_a_request_flood_is_bounded() -> None:
    sel = Selector(active="pid", known=frozenset({"computed_torque_pid"}))
    queued = 0
    for k in range(200):
        try:
            sel.request(f"computed_torque_pid@{1000 + k}", 0.0)
            queued += 1
        except ValueError:
            pass
    assert queued == 64 and len(sel.pending) == 64


def test_a_controller_switched_to_is_not_stale_for_having_been_idle() -> None:
    """Selected after a second without setpoints (a deactivated, re-activated controller), it gets its
    stale limit from the switch: the fallback does not take that tick; silent after it, the fallback does."""
    s = Selector(active="pid", fallback="backup", stale_after_s=0.01, known=frozenset({"pid", "backup"}))
    s.tick(0.0)
    s.accepts("pid", 0.0)
    for k in range(1, 101):  # pid silent for 1 s: the backup drives
        s.tick(k * 0.01)
        s.accepts("backup", k * 0.01)
    assert s.active == "backup"
    s.request("pid", 1.0)
    assert s.tick(1.01) and s.active == "pid"  # not overridden by the fallback on the switch's own tick
    s.accepts("backup", 1.01)
    s.tick(1.02)
    assert s.active == "pid"  # within its stale limit
    s.accepts("backup", 1.02)
    s.tick(1.03)
    assert s.active == "backup"  # still silent: the fallback takes over


def test_a_stray_full_of_far_future_requests_cannot_keep_an_operator_from_switching() -> None:
    s = Selector(active="pid", known=frozenset({"pid", "backup"}))
    for _ in range(64):
        s.request("pid@1000", 0.0)
    s.request("backup", 1.0)  # the latest far-future request gives way
    assert s.tick(1.0) and s.active == "backup" and len(s.pending) == 63
    with pytest.raises(ValueError, match="already queued"):
        for _ in range(2):
            s.request("pid@2000", 1.0)  # later than every queued one: refused, nothing dropped
