"""Ziegler-Nichols (ZN paper): Table I, oscillation detection, and both tuning tests on the sim rig."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.laws.ziegler_nichols import oscillation, table_i
from pam_interfaces.rig import read_rig_file
from pam_tools.inprocess import run_inprocess

from ..conftest import CONFIG


def test_table_i_on_the_papers_kc_tc() -> None:
    """ZN paper: Kc = 0.95, Tc = 7.532 s give PID Kp = 0.57, Ti = 3.766 s, Td = 0.9415 s."""
    kp, ti, td = table_i("PID", 0.95, 7.532)
    assert (kp, ti, td) == pytest.approx((0.57, 3.766, 0.9415))
    kp, ti, td = table_i("PI", 0.95, 7.532)
    assert (kp, ti, td) == pytest.approx((0.4275, 7.532 / 1.2, 0.0))
    assert table_i("P", 2.0, 1.0)[1] == math.inf


def test_oscillation_of_a_known_sine() -> None:
    t = np.arange(0.0, 10.0, 0.002)
    period, amplitude, ratio = oscillation(t, 0.003 * np.sin(2 * np.pi * t / 1.7), 1e-5)
    assert period == pytest.approx(1.7, rel=1e-3)
    assert amplitude == pytest.approx(0.003, rel=1e-3)
    assert ratio == pytest.approx(1.0, abs=1e-3)
    assert oscillation(t, 1e-7 * np.sin(t * 9), 1e-5) is None


@pytest.mark.parametrize("controller", ["zn_relay", "zn_autotune"])
def test_tuning_finds_kc_tc_and_then_tracks(controller: str) -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    run = run_inprocess(params, controller, "tune_then_steps", 85.0)
    report = run.reports[controller]
    assert report["phase"] == "run"
    kc, tc = float(report["kc"]), float(report["tc_s"])
    assert 1.0 < kc < 100.0 and 0.05 < tc < 2.0
    after = run.t_s >= 84.0  # last step (50 mm) settled within 4 s
    assert np.abs(run.reference[after, 0] - run.position[after, 0]).max() < 600e-6  # paper: +-600 um (PI)


def test_tuning_aborts_outside_the_safety_band() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    params["controllers"]["zn_autotune"]["abort_max"] = 0.0301  # the first kick leaves the band
    run = run_inprocess(params, "zn_autotune", "tune_then_steps", 12.0)
    report = run.reports["zn_autotune"]
    assert report["phase"] == "aborted"
    assert run.position[:, 0].max() < 0.035
