"""Double-acting cylinder pressing a compliant grinding tool on a surface: fuzzy-ESO paper (rig `cylinder_force`).

Valve (fuzzy-ESO paper Eq. 1-3): p'' + b p' + c p + d = a u, p in bar, u in the valve's input
unit; a = 701.8, b = 108.6, c = 730.3 (static gain a/c = 0.96 bar per unit). The graph
carries pressure setpoints, so the plant takes the setpoint P* and drives the valve with
u = (c / a) P*[bar] + u_dist(t): the controller's u of Eq. 21 is P* = (a / c) u.
Load (Eq. 2): M chi'' + M g cos(theta) = F_p + F_n + f_r with

| term | model here |
|---|---|
| F_p | A p: piston force (A not in the paper: ~2.5e-4 m^2 from 52 N at ~2 bar) |
| F_n | -(k_s chi + c_s chi') while chi > 0: compliant tool on the surface, the measured force |
| f_r | seal friction: Dahl element F_r(p, dir) zeta, amplitude growing with p, weaker retracting |

The force sensor is simulated for validation only (as in the paper): `contact_force` is an
output the recorder keeps, never an input of the fuzzy-ESO law. An input disturbance
u_dist = A_d sin(2 pi f_d t) from t_d (Experiment 2: 0.3 sin(10 pi t) from 15 s) is a
plant parameter. The seal friction is the asymmetric hysteresis between pressure and contact
force. State vector: [t s, p Pa, p' Pa/s, chi m, chi' m/s, zeta].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import param
from pam_interfaces.units import PA_PER_BAR
from pam_sim import kernels
from pam_sim.models import plant_model
from pam_sim.models.common import FineSteps, model_params


@dataclass(frozen=True, kw_only=True)
class CylinderParams:
    """Physical parameters of the `cylinder_force` rig (plant.params)."""

    valve_a: float = param("bar per (unit s^2); a of Eq. 1", gt=0.0)
    valve_b: float = param("1/s; b of Eq. 1", gt=0.0)
    valve_c: float = param("1/s^2; c of Eq. 1", gt=0.0)
    valve_offset_bar_s2: float = param("bar/s^2; d of Eq. 1", default=0.0)
    piston_area_m2: float = param("m^2; effective area A", gt=0.0)
    moving_mass_kg: float = param("kg; M = M1 + M2", gt=0.0)
    axis_angle_rad: float = param("rad; theta between the axis and gravity", ge=0.0, le=math.pi)
    gravity_m_s2: float = param("m/s^2", default=9.81, ge=0.0)
    contact_stiffness_n_per_m: float = param("N/m; k_s of the compliant tool on the surface", gt=0.0)
    contact_damping_n_s_per_m: float = param("N s/m; c_s", ge=0.0)
    seal_friction_n: float = param("N; friction amplitude at 0 bar (extension)", ge=0.0)
    seal_friction_n_per_pa: float = param("N/Pa; growth of the friction amplitude with pressure", ge=0.0)
    retraction_friction_ratio: float = param("friction amplitude while retracting / extending", gt=0.0)
    presliding_m: float = param("m; Dahl presliding displacement", gt=0.0)
    end_stop_m: float = param("m; piston position of the retracted end stop (< 0: off the surface)", lt=0.0)
    end_stop_stiffness_n_per_m: float = param("N/m", gt=0.0)
    disturbance_amplitude: float = param("valve input units; input disturbance amplitude", default=0.0)
    disturbance_frequency_hz: float = param("Hz", default=5.0, gt=0.0)
    disturbance_start_s: float = param("s", default=0.0, ge=0.0)


class CylinderForceModel:
    """Valve, piston, compliant contact and seal-friction hysteresis of the fuzzy-ESO rig."""

    outputs = ("contact_force", "piston")
    chambers = ("cylinder",)

    def __init__(self, params: CylinderParams, kernel: str | None = None) -> None:
        """`kernel`: `python` or `numba` (`pam_control.compiled.kernel_path`; None: PAM_KERNEL)."""
        self.params = params
        self._steps = FineSteps(kernels.cylinder_advance, kernel, lambda dt: self._kernel_constants())
        self.kernel = self._steps.path
        if self._steps.compiled:
            self.advance(self.initial_state(), np.zeros(len(self.chambers)), 1e-3, 0)  # kernels.WARM_UP

    def initial_state(self) -> np.ndarray:
        """At rest on the end stop, unpressurised."""
        p = self.params
        weight = p.moving_mass_kg * p.gravity_m_s2 * math.cos(p.axis_angle_rad)
        chi = p.end_stop_m - max(weight, 0.0) / p.end_stop_stiffness_n_per_m
        return np.array([0.0, 0.0, 0.0, chi, 0.0, 0.0])

    def contact_force(self, chi: float, chi_dot: float) -> float:
        p = self.params
        if chi <= 0.0:
            return 0.0
        return max(p.contact_stiffness_n_per_m * chi + p.contact_damping_n_s_per_m * chi_dot, 0.0)

    def friction_amplitude(self, pressure_pa: float, zeta: float) -> float:
        p = self.params
        amplitude = p.seal_friction_n + p.seal_friction_n_per_pa * max(pressure_pa, 0.0)
        return amplitude if zeta >= 0.0 else amplitude * p.retraction_friction_ratio

    def disturbance(self, t: float) -> float:
        p = self.params
        if p.disturbance_amplitude == 0.0 or t < p.disturbance_start_s:
            return 0.0
        return p.disturbance_amplitude * math.sin(2.0 * math.pi * p.disturbance_frequency_hz * t)

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """Valve by semi-implicit Euler (poles -7 and -101 1/s); piston with implicit damping."""
        p = self.params
        t, pressure, rate, chi, chi_dot, zeta = (float(s) for s in state)
        u = p.valve_c / p.valve_a * float(command_pa[0]) / PA_PER_BAR + self.disturbance(t)
        p_bar, rate_bar = pressure / PA_PER_BAR, rate / PA_PER_BAR
        rate_bar = (rate_bar + dt * (p.valve_a * u - p.valve_c * p_bar - p.valve_offset_bar_s2)) / (
            1.0 + dt * p.valve_b
        )
        p_bar += dt * rate_bar
        if p_bar < 0.0:  # a valve cannot draw a vacuum in the chamber
            p_bar, rate_bar = 0.0, max(rate_bar, 0.0)
        pressure, rate = p_bar * PA_PER_BAR, rate_bar * PA_PER_BAR
        zeta = (zeta + dt * chi_dot / p.presliding_m) / (1.0 + dt * abs(chi_dot) / p.presliding_m)
        force = (
            p.piston_area_m2 * pressure
            - p.moving_mass_kg * p.gravity_m_s2 * math.cos(p.axis_angle_rad)
            - self.friction_amplitude(pressure, zeta) * zeta
        )
        damping = 0.0
        if chi > 0.0:
            force -= p.contact_stiffness_n_per_m * chi
            damping = p.contact_damping_n_s_per_m
        if chi < p.end_stop_m:
            force += p.end_stop_stiffness_n_per_m * (p.end_stop_m - chi)
            damping += 2.0 * math.sqrt(p.end_stop_stiffness_n_per_m * p.moving_mass_kg)
        chi_dot = (chi_dot + dt * force / p.moving_mass_kg) / (1.0 + dt * damping / p.moving_mass_kg)
        chi += dt * chi_dot
        return np.array([t + dt, pressure, rate, chi, chi_dot, zeta])

    def advance(self, state: np.ndarray, command_pa: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """`steps` calls of `step`, by the kernel `pam_sim.kernels.cylinder_advance` (`FineSteps`)."""
        p, run = self.params, self._steps
        u_command = p.valve_c / p.valve_a * float(command_pa[0]) / PA_PER_BAR
        return run.run(run.data(state), run.constants(dt), u_command, dt, 1.0 + dt * p.valve_b, steps)

    def _kernel_constants(self) -> np.ndarray:
        """The constants of `kernels.cylinder_advance`, in `kernels.CYLINDER_CONSTANTS` order."""
        p = self.params
        named = {
            "disturbed": 1.0 if p.disturbance_amplitude != 0.0 else 0.0,
            "amplitude": p.disturbance_amplitude,
            "start": p.disturbance_start_s,
            "omega": 2.0 * math.pi * p.disturbance_frequency_hz,
            "a": p.valve_a,
            "c": p.valve_c,
            "offset": p.valve_offset_bar_s2,
            "presliding": p.presliding_m,
            "area": p.piston_area_m2,
            "mass": p.moving_mass_kg,
            "weight": p.moving_mass_kg * p.gravity_m_s2 * math.cos(p.axis_angle_rad),
            "seal": p.seal_friction_n,
            "seal_per_pa": p.seal_friction_n_per_pa,
            "retraction": p.retraction_friction_ratio,
            "contact_k": p.contact_stiffness_n_per_m,
            "contact_c": p.contact_damping_n_s_per_m,
            "end_stop": p.end_stop_m,
            "end_stop_k": p.end_stop_stiffness_n_per_m,
            "end_stop_damping": 2.0 * math.sqrt(p.end_stop_stiffness_n_per_m * p.moving_mass_kg),
        }
        return np.array([named[name] for name in kernels.CYLINDER_CONSTANTS])

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, velocity, effort, _ = self.measured_floats(state)
        return np.array(position), np.array(velocity), np.array(effort)

    def measured_floats(self, state: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
        """(position, velocity, effort, chamber pressures) as lists: the plant's per-tick read."""
        _, pressure, _, chi, chi_dot, _ = state.tolist() if type(state) is np.ndarray else (float(s) for s in state)
        force = self.contact_force(chi, chi_dot)
        force_rate = self.params.contact_stiffness_n_per_m * chi_dot if chi > 0.0 else 0.0
        piston_force = self.params.piston_area_m2 * pressure
        return [force, chi], [force_rate, chi_dot], [force, piston_force], [pressure]

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[1]])


@plant_model("cylinder_force")
def build(plant_section: Mapping[str, Any]) -> CylinderForceModel:
    """Entry point: the `cylinder_force` model."""
    return CylinderForceModel(model_params(CylinderParams, plant_section))
