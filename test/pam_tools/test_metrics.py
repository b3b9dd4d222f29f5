"""Metrics on analytic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_tools.metrics import step_response, step_segments, tracking


def test_first_order_step_has_known_settling_and_rise() -> None:
    tau = 0.5
    t = np.arange(0.0, 10.0, 1e-4)
    y = 2.0 * (1.0 - np.exp(-t / tau))
    m = step_response(t, y, 0.0, 2.0)
    assert m.settling_time_2pct_s == pytest.approx(-tau * math.log(0.02), abs=2e-4)
    assert m.settling_time_5pct_s == pytest.approx(-tau * math.log(0.05), abs=2e-4)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2e-4)
    assert m.overshoot_pct == 0.0


def test_second_order_overshoot() -> None:
    zeta, wn = 0.3, 5.0
    t = np.arange(0.0, 20.0, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_response(t, y, 0.0, 1.0)
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), abs=0.01)


def test_tracking_of_a_sine_offset() -> None:
    t = np.linspace(0.0, 1.0, 10001)
    r = np.sin(2 * np.pi * t)
    y = r - 0.1
    m = tracking(t, y, r)
    assert m.rmse == pytest.approx(0.1)
    assert m.iae == pytest.approx(0.1)


def test_segments_of_a_staircase() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    r = np.where(t < 1.0, 1.0, np.where(t < 2.0, 3.0, 2.0))
    segments = step_segments(t, r.copy(), r, initial=0.0)
    assert [(s.initial, s.target) for s in segments] == [(0.0, 1.0), (1.0, 3.0), (3.0, 2.0)]
    assert all(s.settling_time_2pct_s == 0.0 for s in segments)
