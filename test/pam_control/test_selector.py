"""The selector: one controller through, scheduled switches, fallback on a stale controller."""

from __future__ import annotations

import pytest

from pam_control.selector import Selector


def test_only_the_active_controller_passes() -> None:
    sel = Selector(active="pi")
    assert sel.accepts("pi", 0.0)
    assert not sel.accepts("ct_pid", 0.0)


def test_scheduled_switch_happens_on_the_first_tick_at_or_after_its_time() -> None:
    sel = Selector(active="pi")
    sel.request("ct_pid@0.05", now_s=0.0)
    assert not sel.tick(0.04)
    assert sel.tick(0.06)
    assert sel.active == "ct_pid"
    assert sel.switches == [(0.06, "ct_pid")]


def test_fallback_takes_over_a_stale_controller() -> None:
    sel = Selector(active="ct_pid", fallback="pi", stale_after_s=0.05)
    for k in range(5):
        t = k * 0.01
        sel.accepts("ct_pid", t)
        sel.accepts("pi", t)
        assert not sel.tick(t + 0.01)
    for k in range(5, 12):  # ct_pid dies, pi keeps publishing
        sel.accepts("pi", k * 0.01)
        sel.tick(k * 0.01 + 0.01)
    assert sel.active == "pi"


def test_malformed_request_is_refused() -> None:
    with pytest.raises(ValueError, match="names no controller"):
        Selector(active="pi").request("@3", 0.0)


def test_fallback_does_not_take_over_at_start_when_the_active_is_late() -> None:
    """At the first tick the fallback's setpoint may arrive before the active's: no switch."""
    sel = Selector(active="ct_pid", fallback="pi", stale_after_s=0.05)
    sel.accepts("pi", 0.0)
    assert not sel.tick(0.0)
    sel.accepts("ct_pid", 0.0)
    assert not sel.tick(0.01)
    assert sel.active == "ct_pid"
