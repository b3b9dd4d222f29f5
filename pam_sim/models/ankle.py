"""Antagonistic ankle exoskeleton: CoRAnT paper, two Festo MAS-20 on an 80 mm pulley (rig `ankle`).

Each muscle follows phi = f(p) - b(p) s' - k(p) s (CoRAnT paper Section 3, Table 1), with
s_b = r (theta + pi/6), s_t = r (pi/6 - theta) and the joint (CoRAnT paper Eq. 1-3):

    (I_l + I_foot) theta'' = r (phi_b - phi_t) - zeta theta' - tau_c tanh(theta'/w) - tau_g(theta) - tau_patient

| paper symbol | here | meaning |
|---|---|---|
| f0, f1 | `force_n`, `force_n_per_pa` | contractile element f(p) = f0 + f1 p |
| k0, k1 | `stiffness_n_per_m`, `stiffness_n_per_m_pa` | spring element k(p) |
| b0i/b0d, b1i/b1d | `damping_*` | damping element, inflation (contracting) / deflation (extending) |
| r | `pulley_radius_m` | 40 mm |
| I_l | `link_inertia_kg_m2` | 0.0023 kg m^2 |
| zeta | `joint_viscous_n_m_s_per_rad` | joint viscous friction of Eq. 3 |
| tau_g | `foot_mass_kg`, `foot_com_m` | gravity of foot + orthotic shoe: m g l cos(theta) |
| d | `patient_stiffness_n_m_per_rad`, `patient_damping_n_m_s_per_rad` | the patient's passive ankle |

A muscle pulls through a cable, so its force is clipped at zero (a slack cable).
Damping switches with the direction of each muscle's own motion (contracting: inflation
values), which is continuous at s' = 0; the paper's sigma of Eq. 5d follows from it.
State vector: [theta rad, theta' rad/s, p_b Pa, p_t Pa].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import param
from pam_sim.models import plant_model
from pam_sim.models.common import model_params, regulator_lag

OFFSET = math.pi / 6.0  # s = r (pi/6 +- theta): both muscles contracted r pi/6 at theta = 0


@dataclass(frozen=True, kw_only=True)
class AnkleParams:
    """Physical parameters of the `ankle` rig (plant.params)."""

    pulley_radius_m: float = param("m; r (80 mm pulley)", gt=0.0)
    link_inertia_kg_m2: float = param("kg m^2; I_l of CoRAnT", gt=0.0)
    foot_inertia_kg_m2: float = param("kg m^2; patient's foot about the ankle axis", ge=0.0)
    force_n: float = param("N; f0", ge=0.0)
    force_n_per_pa: float = param("N/Pa; f1", gt=0.0)
    stiffness_n_per_m: float = param("N/m; k0", gt=0.0)
    stiffness_n_per_m_pa: float = param("N/(m Pa); k1", ge=0.0)
    damping_inflation_n_s_per_m: float = param("N s/m; b0i", gt=0.0)
    damping_inflation_n_s_per_m_pa: float = param("N s/(m Pa); b1i")
    damping_deflation_n_s_per_m: float = param("N s/m; b0d", gt=0.0)
    damping_deflation_n_s_per_m_pa: float = param("N s/(m Pa); b1d")
    joint_viscous_n_m_s_per_rad: float = param("N m s/rad; zeta", ge=0.0)
    joint_coulomb_n_m: float = param("N m; joint Coulomb friction (tanh-smoothed)", ge=0.0)
    joint_coulomb_velocity_rad_s: float = param("rad/s; smoothing width w of the Coulomb term", gt=0.0)
    foot_mass_kg: float = param("kg; foot + orthotic shoe", ge=0.0)
    foot_com_m: float = param("m; distance of their centre of mass from the ankle axis", ge=0.0)
    gravity_m_s2: float = param("m/s^2", default=9.81, ge=0.0)
    patient_stiffness_n_m_per_rad: float = param("N m/rad; patient's passive ankle stiffness", ge=0.0)
    patient_damping_n_m_s_per_rad: float = param("N m s/rad; patient's passive ankle damping", ge=0.0)
    regulator_time_constant_s: float = param("s; first-order lag of each MPPE regulator", gt=0.0)


class AnkleModel:
    """CoRAnT: the joint of Eq. 3 driven by two three-element muscles."""

    outputs = ("ankle",)
    chambers = ("biceps", "triceps")

    def __init__(self, params: AnkleParams) -> None:
        self.params = params

    def initial_state(self) -> np.ndarray:
        return np.zeros(4)

    def damping(self, pressure_pa: float, contracting: bool) -> float:
        p = self.params
        if contracting:
            value = p.damping_inflation_n_s_per_m + p.damping_inflation_n_s_per_m_pa * pressure_pa
        else:
            value = p.damping_deflation_n_s_per_m + p.damping_deflation_n_s_per_m_pa * pressure_pa
        return max(value, 0.0)

    def muscle_force(self, pressure_pa: float, contraction_m: float, rate_m_s: float) -> float:
        """phi = f(p) - b(p) s' - k(p) s, clipped at zero (a cable cannot push)."""
        p = self.params
        phi = (
            p.force_n
            + p.force_n_per_pa * pressure_pa
            - self.damping(pressure_pa, rate_m_s >= 0.0) * rate_m_s
            - (p.stiffness_n_per_m + p.stiffness_n_per_m_pa * pressure_pa) * contraction_m
        )
        return phi if phi > 0.0 else 0.0

    def gravity_torque(self, theta: float) -> float:
        """tau_g(theta): the foot's weight about the ankle, foot horizontal at theta = 0."""
        p = self.params
        return p.foot_mass_kg * p.gravity_m_s2 * p.foot_com_m * math.cos(theta)

    def load_torque(self, theta: float, omega: float) -> float:
        """Everything but the muscles that resists the joint: gravity, friction, the patient."""
        p = self.params
        return (
            self.gravity_torque(theta)
            + p.patient_stiffness_n_m_per_rad * theta
            + p.joint_coulomb_n_m * math.tanh(omega / p.joint_coulomb_velocity_rad_s)
        )

    def muscle_torque(self, theta: float, omega: float, p_b: float, p_t: float) -> float:
        """CoRAnT paper Eq. 1-2: tau = (phi_b - phi_t) r."""
        r = self.params.pulley_radius_m
        phi_b = self.muscle_force(p_b, r * (theta + OFFSET), r * omega)
        phi_t = self.muscle_force(p_t, r * (OFFSET - theta), -r * omega)
        return (phi_b - phi_t) * r

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """Semi-implicit: the viscous terms (muscles, joint, patient) are taken implicitly."""
        theta, omega, p_b, p_t = (float(s) for s in state)
        return np.array(self.fine_step(theta, omega, p_b, p_t, float(command_pa[0]), float(command_pa[1]), dt))

    def advance(self, state: np.ndarray, command_pa: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """`steps` fine steps in plain floats (one array per period, not per fine step)."""
        theta, omega, p_b, p_t = (float(s) for s in state)
        c_b, c_t = float(command_pa[0]), float(command_pa[1])
        for _ in range(steps):
            theta, omega, p_b, p_t = self.fine_step(theta, omega, p_b, p_t, c_b, c_t, dt)
        return np.array([theta, omega, p_b, p_t])

    def fine_step(
        self, theta: float, omega: float, p_b: float, p_t: float, c_b: float, c_t: float, dt: float
    ) -> tuple[float, float, float, float]:
        """One step of `step`, on floats: commands c_b, c_t (Pa) held."""
        p = self.params
        p_b = regulator_lag(p_b, c_b, dt, p.regulator_time_constant_s)
        p_t = regulator_lag(p_t, c_t, dt, p.regulator_time_constant_s)
        r = p.pulley_radius_m
        inertia = p.link_inertia_kg_m2 + p.foot_inertia_kg_m2
        # split the muscle torque into its velocity-free part and an angular damping
        static = self.muscle_torque(theta, 0.0, p_b, p_t)
        muscle_damping = r * r * (self.damping(p_b, omega >= 0.0) + self.damping(p_t, omega < 0.0))
        damping = muscle_damping + p.joint_viscous_n_m_s_per_rad + p.patient_damping_n_m_s_per_rad
        torque = static - self.load_torque(theta, omega)
        omega = (omega + dt * torque / inertia) / (1.0 + dt * damping / inertia)
        theta += dt * omega
        return theta, omega, p_b, p_t

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, velocity, effort, _ = self.measured_floats(state)
        return np.array(position), np.array(velocity), np.array(effort)

    def measured_floats(self, state: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
        """(position, velocity, effort, chamber pressures) as lists: the plant's per-tick read."""
        theta, omega, p_b, p_t = state.tolist() if type(state) is np.ndarray else (float(s) for s in state)
        return [theta], [omega], [self.muscle_torque(theta, omega, p_b, p_t)], [p_b, p_t]

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[2], state[3]])


@plant_model("ankle")
def build(plant_section: Mapping[str, Any]) -> AnkleModel:
    """Entry point: the `ankle` model."""
    return AnkleModel(model_params(AnkleParams, plant_section))
