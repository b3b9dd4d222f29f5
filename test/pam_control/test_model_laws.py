"""Computed torque + PID (CoRAnT paper) and LQR (dual-PAM paper) on their rigs, in-process."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pam_control.laws import build_law
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section
from pam_tools.inprocess import run_inprocess
from pam_tools.metrics import settling_time

from ..conftest import CONFIG


@pytest.fixture(scope="module")
def ankle() -> dict:
    return read_rig_file(CONFIG / "ankle.yaml")


@pytest.fixture(scope="module")
def arm() -> dict:
    return read_rig_file(CONFIG / "dual_pam_arm.yaml")


def sinusoid_rmse_deg(params: dict, controller: str, scenario: str) -> float:
    run = run_inprocess(params, controller, scenario, 8.0)
    settled = run.t_s >= 2.0
    return float(np.degrees(np.sqrt(np.mean((run.reference[settled, 0] - run.position[settled, 0]) ** 2))))


def test_ct_pid_tracks_the_papers_sinusoids(ankle: dict) -> None:
    """CoRAnT paper Fig. 5 (hardware): 1.25 deg at 0.5 Hz, 1.76 deg at 1 Hz. Sim: same order."""
    assert sinusoid_rmse_deg(ankle, "ct_pid", "sinusoid_0p5hz") < 2.0
    assert sinusoid_rmse_deg(ankle, "ct_pid", "sinusoid_1hz") < 3.5


def test_compensation_beats_pid_alone(ankle: dict) -> None:
    """CoRAnT paper Fig. 6 ablation: the Eq. 6 compensation at least halves the PID's error."""
    with_ct = sinusoid_rmse_deg(ankle, "ct_pid", "sinusoid_0p5hz")
    alone = sinusoid_rmse_deg(ankle, "pid_only", "sinusoid_0p5hz")
    assert with_ct < 0.5 * alone


def test_ct_pid_step_error_small_after_transient(ankle: dict) -> None:
    run = run_inprocess(ankle, "ct_pid", "step_minus15", 3.0)
    after = run.t_s >= 2.5
    assert np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0])).max() < 1.0


def test_ct_pid_pressures_respect_the_cap(ankle: dict) -> None:
    run = run_inprocess(ankle, "ct_pid", "step_plus15", 3.0)
    assert run.setpoint_pa.max() <= 5.7e5 + 1e-6
    assert run.setpoint_pa.min() >= 0.0


def test_lqr_reaches_the_papers_target_within_5s(arm: dict) -> None:
    """Dual-PAM paper Fig. 2: all four states at target within 5 s, no residual vibration."""
    run = run_inprocess(arm, "lqr", "raise_shoulder", 8.0)
    targets = [0.5266, 0.5255, 0.175, 0.275]
    for i, target in enumerate(targets):
        y = run.position[:, i]
        assert settling_time(run.t_s, y, target, 0.02 * abs(target - y[0])) < 5.0
        tail = y[run.t_s > 6.0]
        assert tail.max() - tail.min() < 1e-4


def test_lqr_design_is_stable_in_discrete_time(arm: dict) -> None:
    law = build_law(rig_section(arm), arm, "lqr")
    assert np.abs(law.closed_loop_poles).max() < 1.0


@pytest.mark.parametrize(("rig", "law_block"), [
    ("single_pam", {"law": "computed_torque_pid"}),
    ("ankle", {"law": "lqr", "target_rad": [0.1, 0.1]}),
])
def test_law_that_does_not_fit_the_rig_is_refused(rig: str, law_block: dict) -> None:
    params = copy.deepcopy(read_rig_file(CONFIG / f"{rig}.yaml"))
    params["controllers"]["misfit"] = law_block
    with pytest.raises(ConfigError, match=r"controllers\.misfit"):
        build_law(rig_section(params), params, "misfit")


def test_switch_is_bumpless(ankle: dict) -> None:
    run = run_inprocess(ankle, "pi", "sinusoid_0p5hz", 4.0, standby=("ct_pid",), schedule=("ct_pid@2.0",))
    k = int(np.searchsorted(run.t_s, 2.0))
    jump = abs(run.applied_pa[k, 0] - run.applied_pa[k - 1, 0])
    typical = np.median(np.abs(np.diff(run.applied_pa[:, 0])))
    assert jump < 2.0 * typical
    assert jump < 2000.0  # Pa, i.e. 0.02 bar
