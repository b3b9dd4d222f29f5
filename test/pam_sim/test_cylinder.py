"""The cylinder rig of the fuzzy-ESO paper: valve response, contact force, hysteresis, identification."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.hysteresis import DirectInverseHysteresis, PlayOperators, regressors
from pam_interfaces.rig import read_rig_file
from pam_sim.models import build_model
from pam_tools.calibrate.hysteresis import PAPER_THRESHOLDS, fit, record_excitation, replay_rmse

from ..conftest import CONFIG

DT = 5e-4


@pytest.fixture
def params() -> dict:
    return read_rig_file(CONFIG / "cylinder_force.yaml")


def test_valve_step_matches_the_second_order_model(params: dict) -> None:
    """p'' + b p' + c p = a u: static gain a/c, and the step at 0.2 s against the exact solution."""
    model = build_model(params["plant"])
    a, b, c = 701.8, 108.6, 730.3
    u = 1.0
    state = model.initial_state()
    command = np.array([a / c * u * 1e5])
    trace = []
    for _ in range(int(3.0 / DT)):
        state = model.step(state, command, DT)
        trace.append(state[1] / 1e5)
    assert trace[-1] == pytest.approx(a / c * u, rel=1e-4)
    s1, s2 = np.roots([1.0, b, c])  # exact step response of the second-order valve
    k = int(0.2 / DT) - 1
    t = (k + 1) * DT
    exact = a / c * u * (1 + (s2 * math.exp(s1 * t) - s1 * math.exp(s2 * t)) / (s1 - s2))
    assert trace[k] == pytest.approx(exact, abs=0.01)


def test_contact_force_shows_asymmetric_hysteresis(params: dict) -> None:
    """The same pressure gives more force when unloading than when loading; the widths differ."""
    model = build_model(params["plant"])
    state = model.initial_state()
    force_at = {}
    for label, pressure in (("up", 1.0e5), ("top", 2.0e5), ("down", 1.0e5)):
        for _ in range(int(2.0 / DT)):
            state = model.step(state, np.array([pressure]), DT)
        force_at[label] = model.measured_outputs(state)[0][0]
    assert force_at["down"] > force_at["up"] + 1.0
    p = model.params
    width = force_at["down"] - force_at["up"]
    amplitude = p.seal_friction_n + p.seal_friction_n_per_pa * 1e5
    assert width == pytest.approx(amplitude * (1 + p.retraction_friction_ratio), rel=0.05)


def test_play_operator_follows_eq10() -> None:
    play = PlayOperators([0.0, 0.2])
    play.reset(0.0)
    assert play(0.5).tolist() == pytest.approx([0.5, 0.3])  # rising: max(f - r, s)
    assert play(0.4).tolist() == pytest.approx([0.4, 0.3])  # falling: min(f, s)
    assert play(0.4).tolist() == pytest.approx([0.4, 0.3])  # constant: held
    assert play(0.1).tolist() == pytest.approx([0.1, 0.1])
    assert play(0.25).tolist() == pytest.approx([0.25, 0.1])


@pytest.mark.slow
def test_identification_reaches_the_papers_accuracy(params: dict) -> None:
    """Eq. 43 excitation, Eq. 42 form: pressure RMSE of the order of the paper's 0.0217 bar."""
    record = record_excitation(params, 25.0)
    config, rmse = fit(record, np.linspace(0.01, 0.03, 5))
    assert rmse < 0.03
    assert config.weights[0] >= 0.0 and all(w <= 0.0 for w in config.weights[1:])
    assert replay_rmse(config, record) == pytest.approx(rmse, rel=1e-9)  # online model == fit
    model = DirectInverseHysteresis(config)
    model.reset(0.0)
    assert regressors(record.force_n[:3], config.k_h, PAPER_THRESHOLDS, 5).shape == (3, 13)


@pytest.mark.slow
def test_comparison_model_eq44_is_fitted(params: dict) -> None:
    """The paper's Table 1 comparison model (Eq. 44) fitted on the same record."""
    from pam_tools.calibrate.hysteresis import fit_comparison

    record = record_excitation(params, 25.0)
    assert fit_comparison(record, 0.0125) < 0.05
