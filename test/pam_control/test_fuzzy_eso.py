"""Fuzzy ESO + BLF (fuzzy-ESO paper) against its PID on the simulated cylinder: both experiments."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from pam_control.hysteresis import regressors
from pam_control.laws.fuzzy_eso import CENTRES, FuzzyEso, fuzzy_basis
from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess
from pam_tools.calibrate.hysteresis import identification_hash

from ..conftest import CONFIG

EXPERIMENTS = {"experiment_1": ("fuzzy_eso_blf", 0.0), "experiment_2": ("fuzzy_eso_blf_exp2", 0.3)}


@pytest.fixture(scope="module")
def results() -> dict:
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    out = {}
    for experiment, (proposed, disturbance) in EXPERIMENTS.items():
        run_params = copy.deepcopy(params)
        run_params["plant"]["params"]["disturbance_amplitude"] = disturbance
        for controller in (proposed, "pressure_pid"):
            run = run_inprocess(run_params, controller, experiment, 25.0)
            settled = run.t_s >= 1.0
            error = run.reference[settled, 0] - run.position[settled, 0]
            rmse = float(np.sqrt(np.mean(error**2)))
            out[(experiment, controller)] = (rmse, run.reports.get(controller, {}), float(np.mean(error)))
    return out


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
@pytest.mark.slow
def test_proposed_law_beats_the_pid_on_force_rmse(results: dict, experiment: str) -> None:
    """fuzzy-ESO paper Tables 2-3 (hardware): 1.33 vs 2.84 N and 1.31 vs 3.37 N."""
    proposed = results[(experiment, EXPERIMENTS[experiment][0])][0]
    pid = results[(experiment, "pressure_pid")][0]
    assert proposed < 0.75 * pid
    assert proposed < 3.0


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_force_error_has_no_bias(results: dict, experiment: str) -> None:
    """Fitted on the force clipped as the planner clips it, the inverse model's mean force error is
    0.05 / -0.29 N (fitted on unclipped force at theta = 60 deg it is +2.09 N, Exp. 1, RMSE 2.17 N).
    At theta = pi/2 an unclipped refit is unbiased too (-0.04 N), so the clip itself is held by
    `test_identification_and_planner_clip_the_force_alike`."""
    assert abs(results[(experiment, EXPERIMENTS[experiment][0])][2]) < 0.5


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_state_constraints_are_never_violated(results: dict, experiment: str) -> None:
    report = results[(experiment, EXPERIMENTS[experiment][0])][1]
    assert report["violations_z1"] == "0"
    assert report["violations_z2"] == "0"
    assert float(report["min_margin_z1_bar"]) > 0.0 and float(report["min_margin_z2_bar_s"]) > 0.0


def test_observer_tracks_the_pressure(results: dict) -> None:
    report = results[("experiment_1", "fuzzy_eso_blf")][1]
    assert float(report["observer_rms_error_bar"]) < 0.005


def test_fuzzy_basis_is_a_partition_of_unity() -> None:
    for x1, x2 in ((0.0, 0.0), (1.5, -3.0), (5.0, 5.0)):
        phi = fuzzy_basis(x1, x2)
        assert len(phi) == len(CENTRES) == 11
        assert phi.sum() == pytest.approx(1.0)
        assert np.all(phi >= 0.0)


def test_eso_converges_on_the_exact_valve() -> None:
    """Eq. 11 on p'' = a u - b p' - c p + d with a constant d: x_e -> d, x2 -> p'."""
    a, b, c, d = 701.8, 108.6, 730.3, 50.0
    eso = FuzzyEso(90.0, a, b, c)
    p = rate = 0.0
    dt = 1e-4
    for _ in range(int(3.0 / dt)):
        u = 1.0
        accel = a * u - b * rate - c * p + d
        eso.step(p, u, 0.0, dt)
        rate += dt * accel
        p += dt * rate
    assert eso.xe == pytest.approx(d, rel=0.02)
    assert eso.x2 == pytest.approx(rate, abs=1e-3)


def test_identification_is_current_and_copied_into_the_rig() -> None:
    """The recorded identification matches the rig's plant (hash) and every planner block holds it."""
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    identified = yaml.safe_load((CONFIG / "cylinder_force_hysteresis.yaml").read_text())
    assert identified["identification"]["plant_sha256_16"] == identification_hash(params)
    for name in ("fuzzy_eso_blf", "fuzzy_eso_blf_exp2", "pressure_pid"):
        assert params["controllers"][name]["planner"]["inverse_hysteresis"] == identified["inverse_hysteresis"]


def test_identification_and_planner_clip_the_force_alike() -> None:
    """Negative (noisy, pre-contact) forces enter the fit as 0 N, as the planner feeds them."""
    forces = np.array([0.0, -0.1, 0.2, -0.05, 3.0, 1.0])
    assert np.array_equal(
        regressors(forces, 0.06, (0.0, 0.125), 2), regressors(np.maximum(forces, 0.0), 0.06, (0.0, 0.125), 2)
    )
