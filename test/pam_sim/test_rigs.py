"""Horizontal PAM (ZN paper), ankle (CoRAnT paper) and dual-PAM arm against their papers and physics."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model

from ..conftest import CONFIG


def model_of(rig: str):
    return build_model(read_rig_file(CONFIG / f"{rig}.yaml")["plant"])


def hold(model, state: np.ndarray, command: list[float], seconds: float, dt: float = 5e-4) -> np.ndarray:
    for _ in range(int(seconds / dt)):
        state = model.step(state, np.array(command), dt)
    return state


# --- single_pam_horizontal (ZN paper) -------------------------------------------------------
def test_horizontal_contraction_range_10_to_55mm() -> None:
    """ZN paper Section III: 0.5-5.5 bar gives 10-55 mm; open loop, friction stops the table
    short by at most F_s / K(P)."""
    model = model_of("single_pam_horizontal")
    for pressure, expected_mm in ((0.5e5, 10.0), (5.5e5, 55.0)):
        assert model.static_contraction(pressure) * 1e3 == pytest.approx(expected_mm, abs=0.01)
        state = hold(model, model.initial_state(), [pressure], 3.0)
        band_mm = model.params.friction_static_n / model.stiffness(pressure) * 1e3
        assert expected_mm - band_mm - 0.01 <= state[0] * 1e3 <= expected_mm + 0.01


def test_horizontal_table_sticks_below_breakaway() -> None:
    """Static friction: a force below F_s does not move the table (beyond presliding)."""
    model = model_of("single_pam_horizontal")
    p = model.params
    state = hold(model, model.initial_state(), [0.5e5], 3.0)
    x0 = state[0]
    # a pressure change whose force change stays below the static friction
    delta = 0.5 * p.friction_static_n / p.contractile_n_per_pa
    moved = hold(model, state, [0.5e5 + delta], 2.0)
    frictionless = 0.5 * p.friction_static_n / model.stiffness(0.5e5 + delta)
    assert abs(moved[0] - x0) < 0.1 * frictionless  # presliding creep only


def test_horizontal_lugre_without_friction_is_no_spring() -> None:
    """With F_c = F_s = 0 the bristles carry no load (z = 0): the table reaches
    the frictionless equilibrium f1 P / K(P), instead of being held by a sigma0 = 3 MN/m spring."""
    plant = copy.deepcopy(read_rig_file(CONFIG / "single_pam_horizontal.yaml")["plant"])
    plant["params"].update(friction_coulomb_n=0.0, friction_static_n=0.0)
    model = build_model(plant)
    state = hold(model, model.initial_state(), [3e5], 3.0)
    assert state[2] == 0.0  # bristle deflection
    assert state[0] == pytest.approx(model.static_contraction(3e5), abs=1e-6)


def test_horizontal_pi_limit_cycle_at_low_contraction(single_pam_params: dict) -> None:
    """The ZN paper's limit cycle at low contraction: the PI hunts at 10 mm, not at 40 mm."""
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    params["scenarios"]["low"] = {"kind": "steps", "times_s": [0.0], "values": [0.01]}
    params["scenarios"]["mid"] = {"kind": "steps", "times_s": [0.0], "values": [0.04]}
    spread = {}
    for name in ("low", "mid"):
        run = run_inprocess(params, "pid", name, 12.0)
        tail = run.position[run.t_s > 6.0, 0]
        spread[name] = float(tail.max() - tail.min())
    assert spread["low"] > 3 * spread["mid"]


# --- ankle (CoRAnT paper) -------------------------------------------------------------------
def test_ankle_rests_at_zero_with_equal_pressures_without_gravity() -> None:
    model = model_of("ankle")
    from dataclasses import replace

    model.params = replace(model.params, foot_mass_kg=0.0, joint_coulomb_n_m=0.0)
    state = np.array([0.2, 0.0, 3e5, 3e5])
    state = hold(model, state, [3e5, 3e5], 5.0, dt=1e-3)
    assert state[0] == pytest.approx(0.0, abs=1e-6)


def test_ankle_torque_per_pressure_matches_eq5() -> None:
    """CoRAnT paper Eq. 4-5: at rest, tau = delta dp - alpha theta; delta and alpha from Table 1."""
    model = model_of("ankle")
    p = model.params
    r, p0 = p.pulley_radius_m, 3e5
    alpha = 2 * r * r * (p.stiffness_n_per_m + p.stiffness_n_per_m_pa * p0)
    delta = 2 * r * p.force_n_per_pa - p.stiffness_n_per_m_pa * r * r * math.pi / 3
    for theta, dp in ((0.0, 0.4e5), (0.1, -0.3e5), (-0.2, 0.2e5)):
        torque = model.muscle_torque(theta, 0.0, p0 + dp, p0 - dp)
        assert torque == pytest.approx(delta * dp - alpha * theta, rel=1e-9)
    assert delta * 1e5 == pytest.approx(16.5, abs=0.1)  # N m per bar: positive, as Eq. 6 needs


def test_ankle_energy_does_not_grow_at_constant_pressure() -> None:
    model = model_of("ankle")
    state = np.array([0.3, 0.0, 3.2e5, 2.8e5])
    p = model.params
    inertia = p.link_inertia_kg_m2 + p.foot_inertia_kg_m2

    def energy(s: np.ndarray) -> float:
        from scipy.integrate import quad

        potential, _ = quad(
            lambda th: (
                -(
                    model.muscle_torque(th, 0.0, s[2], s[3])
                    - model.gravity_torque(th)
                    - p.patient_stiffness_n_m_per_rad * th
                )
            ),
            0.0,
            s[0],
        )
        return 0.5 * inertia * s[1] ** 2 + potential

    energies = []
    for _ in range(100):
        state = hold(model, state, [3.2e5, 2.8e5], 0.01, dt=1e-3)
        energies.append(energy(state))
    assert np.all(np.diff(energies) <= 1e-9)


# --- dual_pam_arm (dual-PAM paper) ----------------------------------------------------------
def test_arm_targets_satisfy_eq2() -> None:
    model = model_of("dual_pam_arm")
    assert model.angle_for_length(0, 0.175) == pytest.approx(0.5266, abs=1e-4)
    assert model.angle_for_length(1, 0.275) == pytest.approx(0.5255, abs=1e-4)
    assert model.muscle_length(0, 0.0) == pytest.approx(0.2)
    assert model.muscle_length(1, 0.0) == pytest.approx(0.3)


def test_arm_equilibrium_at_the_paper_target() -> None:
    model = model_of("dual_pam_arm")
    theta = np.array([0.5266, 0.5255])
    pressures = model.equilibrium_pressures(theta)
    assert 0.5e5 < pressures[0] < 2e5 and 0.2e5 < pressures[1] < 1e5  # the ranges of the paper's Fig. 3
    state = np.array([*theta, 0.0, 0.0, *pressures])
    assert np.abs(model.acceleration(state)).max() < 1e-10
    settled = hold(model, state, list(pressures), 2.0, dt=1e-3)
    assert np.abs(settled[:2] - theta).max() < 1e-9


@pytest.mark.parametrize("theta", [(0.5266, 0.5255), (0.3, 0.2), (0.8, 0.6)])
def test_arm_linearisation_matches_numerical_jacobian(theta: tuple[float, float]) -> None:
    model = model_of("dual_pam_arm")
    a_mat, b_mat, u_op = model.linearize(np.array(theta))

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.concatenate([x[2:], model.acceleration(np.array([*x, *u]))])

    x0 = np.array([*theta, 0.0, 0.0])
    a_num = np.zeros((4, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = 1e-6
        a_num[:, j] = (f(x0 + d, u_op) - f(x0 - d, u_op)) / 2e-6
    b_num = np.zeros((4, 2))
    for j in range(2):
        d = np.zeros(2)
        d[j] = 1.0
        b_num[:, j] = (f(x0, u_op + d) - f(x0, u_op - d)) / 2.0
    assert np.allclose(a_mat, a_num, rtol=1e-6, atol=1e-6 * np.abs(a_mat).max())
    assert np.allclose(b_mat, b_num, rtol=1e-6, atol=1e-9 * np.abs(b_mat).max())


def test_arm_energy_is_conserved_without_damping() -> None:
    """Passivity: with pressures held, gravity + springs + muscles conserve energy (no damping)."""
    model = model_of("dual_pam_arm")
    state = np.array([0.2, 0.1, 0.0, 0.0, 1.0e5, 0.6e5])
    p = model.params

    def energy(s: np.ndarray) -> float:
        from scipy.integrate import quad

        th1, th2, w1, w2 = s[:4]
        kinetic = 0.5 * np.array([w1, w2]) @ model.mass_matrix(th2) @ np.array([w1, w2])
        gravity = -(0.5 * p.upper_mass_kg + p.lower_mass_kg) * p.gravity_m_s2 * p.upper_length_m * math.cos(
            th1
        ) - 0.5 * p.lower_mass_kg * p.gravity_m_s2 * p.lower_length_m * math.cos(th1 + th2)
        elastic = sum(
            quad(lambda th, i=i: -(model.muscle_torque(i, th, 0.0, s[4 + i]) + model.spring_torque(i, th)), 0.0, s[i])[
                0
            ]
            for i in range(2)
        )
        return kinetic + gravity + elastic

    from dataclasses import replace

    model.muscles = tuple(replace(m, d0=0.0, d1=0.0) for m in model.muscles)  # muscle damping off
    e0 = energy(state)
    state = hold(model, state, [1.0e5, 0.6e5], 2.0, dt=1e-4)
    assert energy(state) == pytest.approx(e0, abs=2e-3 * abs(e0) + 1e-3)
