"""Single horizontal PAM on a lubricated table: ZN paper, Festo MAS-20-250N (rig `single_pam_horizontal`).

Three-element model (ZN paper Eq. 1): M x'' + B(P) x' + K(P) x = Fce(P) - F_L - F_f, with
the paper's low moving mass kept small but nonzero, and a LuGre friction F_f on the table:
static friction above Coulomb friction with a Stribeck drop, which is what gives the
stick-slip limit cycle the paper saw at low contraction. Parameters are chosen so the
static map spans 10-55 mm over 0.5-5.5 bar (ZN paper Section III) with the MAS-20's
blocked-force slope of about 250 N/bar.

| symbol | here |
|---|---|
| Fce(P) = f1 P | `contractile_n_per_pa` |
| K(P) = k0 + k1 P | `stiffness_n_per_m`, `stiffness_n_per_m_pa` |
| B(P) = b0 + b1 P | `damping_n_s_per_m`, `damping_n_s_per_m_pa` |
| LuGre sigma0, sigma1, sigma2, F_c, F_s, v_s | `friction_*` |

State vector: [x contraction m, x' m/s, z bristle deflection m, P chamber gauge Pa].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import ConfigError, param
from pam_sim import kernels
from pam_sim.models import plant_model
from pam_sim.models.common import FineSteps, model_params, regulator_lag


@dataclass(frozen=True, kw_only=True)
class HorizontalPamParams:
    """Physical parameters of the `single_pam_horizontal` rig (plant.params)."""

    nominal_length_m: float = param("m; MAS-20-250N nominal length", gt=0.0)
    moving_mass_kg: float = param("kg; table carriage + half the muscle", gt=0.0)
    contractile_n_per_pa: float = param("N/Pa; f1 of Fce = f1 P", gt=0.0)
    stiffness_n_per_m: float = param("N/m; k0 of K(P) = k0 + k1 P", gt=0.0)
    stiffness_n_per_m_pa: float = param("N/(m Pa); k1", ge=0.0)
    damping_n_s_per_m: float = param("N s/m; b0 of B(P) = b0 + b1 P", gt=0.0)
    damping_n_s_per_m_pa: float = param("N s/(m Pa); b1", ge=0.0)
    load_force_n: float = param("N; external load F_L (horizontal: none)", default=0.0, ge=0.0)
    friction_coulomb_n: float = param("N; LuGre F_c", ge=0.0)
    friction_static_n: float = param("N; LuGre F_s (>= F_c)", ge=0.0)
    friction_stribeck_m_per_s: float = param("m/s; LuGre v_s", gt=0.0)
    friction_stiffness_n_per_m: float = param("N/m; LuGre sigma0", gt=0.0)
    friction_damping_n_s_per_m: float = param("N s/m; LuGre sigma1", ge=0.0)
    friction_viscous_n_s_per_m: float = param("N s/m; LuGre sigma2", ge=0.0)
    regulator_time_constant_s: float = param("s; first-order lag of the MPPE regulator", gt=0.0)

    def validate(self, prefix: str) -> None:
        if self.friction_static_n < self.friction_coulomb_n:
            raise ConfigError(f"{prefix}.friction_static_n", "must be >= friction_coulomb_n")


class HorizontalPamModel:
    """ZN paper Eq. 1 with a LuGre table friction."""

    outputs = ("contraction",)
    chambers = ("muscle",)

    def __init__(self, params: HorizontalPamParams, kernel: str | None = None) -> None:
        """`kernel`: `python` or `numba` (`pam_control.compiled.kernel_path`; None: PAM_KERNEL)."""
        self.params = params
        self._steps = FineSteps(kernels.horizontal_advance, kernel, self._kernel_constants)
        self.kernel = self._steps.path
        if self._steps.compiled:
            self.advance(self.initial_state(), np.zeros(len(self.chambers)), 1e-3, 0)  # kernels.WARM_UP

    def output_range(self) -> tuple[tuple[float, float], ...]:
        """A muscle contracts by less than its nominal length (and extends by less than it)."""
        length = self.params.nominal_length_m
        return ((-length, length),)

    def initial_state(self) -> np.ndarray:
        return np.zeros(4)

    def stiffness(self, pressure_pa: float) -> float:
        return self.params.stiffness_n_per_m + self.params.stiffness_n_per_m_pa * pressure_pa

    def static_contraction(self, pressure_pa: float) -> float:
        """Frictionless equilibrium of Eq. 2: x = (Fce - F_L) / K."""
        force = self.params.contractile_n_per_pa * pressure_pa - self.params.load_force_n
        return max(force, 0.0) / self.stiffness(pressure_pa)

    def friction_limit(self, velocity: float) -> float:
        """LuGre g(v): the Stribeck curve, F_c + (F_s - F_c) exp(-(v/v_s)^2)."""
        p = self.params
        return p.friction_coulomb_n + (p.friction_static_n - p.friction_coulomb_n) * math.exp(
            -((velocity / p.friction_stribeck_m_per_s) ** 2)
        )

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """Semi-implicit step: implicit muscle damping and bristle state, exact regulator lag."""
        p = self.params
        x, v, z, pressure = (float(s) for s in state)
        pressure = regulator_lag(pressure, float(command_pa[0]), dt, p.regulator_time_constant_s)
        sigma0 = p.friction_stiffness_n_per_m
        g = self.friction_limit(v)
        # LuGre dz/dt = v - sigma0 |v| z / g(v), implicit in z. Its steady state |z| = g / sigma0
        # vanishes with g: without Coulomb and static friction (F_c = F_s = 0) the bristles carry
        # no load, z = 0 (not z = int v dt, which would be a sigma0 = 3 MN/m spring to the table).
        z_new = (z + dt * v) / (1.0 + dt * sigma0 * abs(v) / g) if g > 0.0 else 0.0
        z_dot = (z_new - z) / dt
        friction = sigma0 * z_new + p.friction_damping_n_s_per_m * z_dot
        damping = p.damping_n_s_per_m + p.damping_n_s_per_m_pa * pressure + p.friction_viscous_n_s_per_m
        force = p.contractile_n_per_pa * pressure - p.load_force_n - self.stiffness(pressure) * x - friction
        v = (v + dt * force / p.moving_mass_kg) / (1.0 + dt * damping / p.moving_mass_kg)
        x += dt * v
        return np.array([x, v, z_new, pressure])

    def advance(self, state: np.ndarray, command_pa: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """`steps` calls of `step`, by the kernel `pam_sim.kernels.horizontal_advance` (`FineSteps`)."""
        run = self._steps
        return run.run(run.data(state), run.constants(dt), float(command_pa[0]), dt, steps)

    def _kernel_constants(self, dt: float) -> np.ndarray:
        """The constants of `kernels.horizontal_advance` for fine step `dt`, in `kernels.HORIZONTAL_CONSTANTS` order."""
        p = self.params
        named = {
            "lag": 1.0 - math.exp(-dt / p.regulator_time_constant_s),
            "sigma0": p.friction_stiffness_n_per_m,
            "sigma1": p.friction_damping_n_s_per_m,
            "dt_sigma0": dt * p.friction_stiffness_n_per_m,
            "coulomb": p.friction_coulomb_n,
            "stribeck": p.friction_stribeck_m_per_s,
            "static_excess": p.friction_static_n - p.friction_coulomb_n,
            "b0": p.damping_n_s_per_m,
            "b1": p.damping_n_s_per_m_pa,
            "sigma2": p.friction_viscous_n_s_per_m,
            "f1": p.contractile_n_per_pa,
            "load": p.load_force_n,
            "k0": p.stiffness_n_per_m,
            "k1": p.stiffness_n_per_m_pa,
            "mass": p.moving_mass_kg,
            "two": 2.0,
        }
        return np.array([float(named[name]) for name in kernels.HORIZONTAL_CONSTANTS])

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, velocity, effort, _ = self.measured_floats(state)
        return np.array(position), np.array(velocity), np.array(effort)

    def measured_floats(self, state: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
        """(position, velocity, effort, chamber pressures) as lists: the plant's per-tick read."""
        x, v, _, pressure = state.tolist() if type(state) is np.ndarray else (float(s) for s in state)
        force = self.params.contractile_n_per_pa * pressure - self.stiffness(pressure) * x
        return [x], [v], [force], [pressure]

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[3]])


@plant_model("horizontal_pam")
def build(plant_section: Mapping[str, Any]) -> HorizontalPamModel:
    """Entry point: the `single_pam_horizontal` model."""
    return HorizontalPamModel(model_params(HorizontalPamParams, plant_section))
