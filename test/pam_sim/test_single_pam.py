"""The single-PAM model against the CFTOC paper: Eq. 1-2 statics and the Fig. 6 step points."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pam_interfaces.config import ConfigError
from pam_sim.models import build_model
from pam_sim.models.single_pam import SinglePamModel

DT = 1e-3


def hold(model: SinglePamModel, state: np.ndarray, pressure_pa: float, seconds: float) -> np.ndarray:
    command = np.array([pressure_pa])
    for _ in range(int(seconds / DT)):
        state = model.step(state, command, DT)
    return state


@pytest.fixture
def model(single_pam_params: dict) -> SinglePamModel:
    return build_model(single_pam_params["plant"])


def test_fig6_step_points_within_2mm(model: SinglePamModel) -> None:
    """CFTOC paper Fig. 6: a (0) -> b 80.56 -> c 1.3 -> d 91.59 -> e 84.70 -> d -> c (mm)."""
    state = model.initial_state()
    sequence = [(3e5, 80.56), (0.0, 1.3), (6e5, 91.59), (3e5, 84.70), (6e5, 91.59), (0.0, 1.3)]
    for pressure, expected_mm in sequence:
        state = hold(model, state, pressure, 12.0)
        assert state[0] * 1e3 == pytest.approx(expected_mm, abs=2.0), f"at {pressure / 1e5:.0f} bar"
        assert abs(state[1]) < 1e-4  # settled


def test_time_constant_of_the_order_of_a_second(model: SinglePamModel) -> None:
    state = model.initial_state()
    xs = []
    for _ in range(int(10.0 / DT)):
        state = model.step(state, np.array([3e5]), DT)
        xs.append(state[0])
    xs = np.array(xs)
    tau = np.argmax(xs >= 0.632 * xs[-1]) * DT
    assert 0.2 < tau < 2.0


def test_steady_state_matches_eq1_eq2_solved_by_scipy(model: SinglePamModel) -> None:
    """After a long inflation the friction state is +1; statics then solve Eq. 2 with x' = 0."""
    for pressure in (1.5e5, 2.5e5, 4.5e5, 5.5e5):
        state = hold(model, model.initial_state(), pressure, 15.0)
        assert state[2] == pytest.approx(1.0, abs=1e-6)
        expected = model.static_contraction(pressure, zeta=1.0)
        assert state[0] == pytest.approx(expected, abs=1e-6)


def test_energy_does_not_grow_at_constant_pressure(model: SinglePamModel) -> None:
    """Passivity: with P held, kinetic + spring + load potential - work of Fce never increases."""
    state = hold(model, model.initial_state(), 3e5, 0.3)  # moving fast, pressure ~ 3 bar
    p = model.params

    def storage(s: np.ndarray) -> float:
        from scipy.integrate import quad

        x, v, pressure = s[0], s[1], s[3]
        work, _ = quad(lambda xi: model.contractile_force(pressure, xi), 0.0, x)
        return 0.5 * p.mass_kg * v * v + 0.5 * model.spring(pressure) * x * x + p.load_force_n * x - work

    state[3] = 3e5  # freeze the chamber at 3 bar from here on
    energies = [storage(state)]
    for _ in range(200):
        for _ in range(10):
            state = model.step(state, np.array([3e5]), DT)
        energies.append(storage(state))
    assert np.all(np.diff(energies) <= 1e-9)


@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("mass_kg", -0.84, "> 0.0"),
        ("spring_n_per_m", [1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0], "positive"),
        ("table_pressure_pa", [0.0, 1.0], "breakpoints"),
        ("colour", "red", "unknown key"),
        ("friction_n", [1.0] * 7, "exceed the load"),
    ],
)
def test_unphysical_parameters_are_refused(single_pam_params: dict, key: str, value: object, problem: str) -> None:
    plant = copy.deepcopy(single_pam_params["plant"])
    plant["params"][key] = value
    with pytest.raises(ConfigError, match=problem) as err:
        build_model(plant)
    assert err.value.key.startswith("plant.params.")


def test_unknown_model_is_refused(single_pam_params: dict) -> None:
    plant = copy.deepcopy(single_pam_params["plant"])
    plant["model"] = "quad_pam"
    with pytest.raises(ConfigError, match="unknown model 'quad_pam'"):
        build_model(plant)
