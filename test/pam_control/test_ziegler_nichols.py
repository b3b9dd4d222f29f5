"""Ziegler-Nichols (ZN paper): Table I, oscillation detection, and both tuning tests on the sim rig."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from pam_control.laws import build_law
from pam_control.laws.ziegler_nichols import oscillation, table_i
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess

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


@pytest.mark.slow
def test_relay_tuning_finds_kc_tc_and_then_tracks() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    run = run_inprocess(params, "zn_pid_relay", "tune_then_steps", 85.0)
    report = run.reports["zn_pid_relay"]
    assert report["phase"] == "run"
    kc, tc = float(report["kc"]), float(report["tc_s"])
    assert 1.0 < kc < 100.0 and 0.05 < tc < 2.0
    after = run.t_s >= 84.0  # last step (50 mm) settled within 4 s
    assert np.abs(run.reference[after, 0] - run.position[after, 0]).max() < 600e-6  # paper: +-600 um (PI)


def ultimate_gain(params: dict, kick: float, duration_s: float, **block: float) -> dict:
    params = copy.deepcopy(params)
    params["controllers"]["zn_pid"].update(kick=kick, **block)
    return run_inprocess(params, "zn_pid", "tune_then_steps", duration_s).reports["zn_pid"]


@pytest.mark.slow
def test_ultimate_gain_of_the_plant_is_amplitude_independent() -> None:
    """Without the regulator's slew limit, table friction and LVDT noise (the
    linear plant), kicks of 20 um and 0.1 mm give the same Kc within 10 %: ~250, Tc ~30 ms."""
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    params["rig"]["limits"]["pressure_slew_pa_per_s"] = 1e9
    params["plant"]["params"].update(friction_coulomb_n=0.0, friction_static_n=0.0)
    params["plant"]["sensors"]["position"].update(noise_std=0.0, resolution=0.0)
    found = [
        ultimate_gain(params, kick, 40.0, initial_gain=200.0, gain_step_ratio=1.05, min_amplitude=1e-7)
        for kick in (2e-5, 1e-4)
    ]
    assert all(r["phase"] == "run" and r["limited_by"] == "none" for r in found)
    kc = [float(r["kc"]) for r in found]
    assert max(kc) / min(kc) < 1.1 and 200.0 < min(kc) < 320.0
    assert all(0.02 < float(r["tc_s"]) < 0.04 for r in found)


@pytest.mark.slow
def test_ultimate_gain_says_when_the_regulator_sets_the_cycle() -> None:
    """On the rig (30 bar/s slew, 2 um noise) kicks of 0.1 and 1 mm sustain the slew limit's cycle (Kc 55.6
    and 20.2 if it were taken for the plant's): both give the same gain, flagged as the actuator's."""
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    found = [ultimate_gain(params, kick, 56.0) for kick in (1e-4, 1e-3)]
    assert all(r["phase"] == "run" and r["limited_by"] == "actuator" for r in found)
    kc = [float(r["kc"]) for r in found]
    assert max(kc) / min(kc) < 1.1


def test_tuning_aborts_outside_the_safety_band() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    params["controllers"]["zn_pid"]["abort_max"] = 0.0301  # the first kick leaves the band
    run = run_inprocess(params, "zn_pid", "tune_then_steps", 12.0)
    report = run.reports["zn_pid"]
    assert report["phase"] == "aborted"
    assert run.position[:, 0].max() < 0.035


def test_the_papers_own_gains_run_as_given_and_hold_its_error_band() -> None:
    """ZN paper Section IV ran Kp 0.57, "Ki" 1.555, "Kd" 0.01 (read as Ti, Td in s): block `zn_pid_paper`.
    Given gains skip Table I; on the 10-50 mm steps each step ends inside the paper's +-600 um."""
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    run = run_inprocess(params, "zn_pid_paper", "steps_10_50mm", 25.0)
    report = run.reports["zn_pid_paper"]
    assert (report["phase"], float(report["kp"]), float(report["ti_s"]), float(report["td_s"])) == (
        "run",
        0.57,
        1.555,
        0.01,
    )
    for start in (0.0, 5.0, 10.0, 15.0, 20.0):  # the last second of each 5 s step
        tail = (run.t_s > start + 4.0) & (run.t_s <= start + 5.0)
        error = np.abs(run.reference[tail, 0] - run.position[tail, 0])
        assert 50e-6 < error.max() < 600e-6  # short of the target (slow integral), inside the paper's band


def test_given_gains_need_a_proportional_gain() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    params["controllers"]["zn_pid_paper"]["kp"] = 0.0
    with pytest.raises(ConfigError, match=r"controllers\.zn_pid_paper\.kp"):
        build_law(rig_section(params), params, "zn_pid_paper")
