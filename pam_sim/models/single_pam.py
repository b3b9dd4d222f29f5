"""Single vertical PAM with load: CFTOC paper Eq. 1-4, Festo MXAM-40 (rig `single_pam`).

| paper symbol | here | meaning |
|---|---|---|
| F (Eq. 1) | `contractile_force` | F = pi r0^2 P [a (1 - eps)^2 - b], a = 3/tan^2(th0), b = 1/sin^2(th0) |
| eps | x / l0 | relative contraction |
| M, D, S (Eq. 2) | `mass_kg`, damping tables, `spring_n_per_m` | M x'' + D x' + S x = Fce - FL |
| D(P), S(P) (Eq. 3-4) | piecewise-linear tables over pressure | the paper's PWL approximations |
| F_L | `load_force_n` | half the muscle's weight (upper end clamped) |

Inflation and deflation. The paper identifies a separate S and D for inflation and
deflation (Eq. 22-23) and shows the hysteresis of Fig. 6 (3 bar reached from below
gives 80.56 mm, from above 84.70 mm). A spring S that switches with the direction of
motion is ill-posed as a plant: at rest, a tiny pressure drop flips to the softer
deflation spring, whose equilibrium lies at *more* contraction, so the muscle moves
the other way and flips back. Here the hysteresis comes from its physical cause, braid
friction (the paper's cause 3), as a rate-independent Dahl element F_f = F_c(P) zeta,
zeta' = (x'/delta)(1 - zeta sgn x'); damping D switches with the sign of x' (well-posed:
the damping force is continuous at x' = 0). Identified with the paper's own Eq. 22 from
simulated steps, S then differs between inflation and deflation as in the paper; the
tables S_inflation(P), S_deflation(P) the CFTOC law needs are produced that way.

State vector: [x contraction m, x' m/s, zeta (-), P chamber gauge pressure Pa].
The regulator is a first-order lag of time constant `regulator_time_constant_s`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import check_braid_angle, max_contraction_m
from pam_sim.models import plant_model
from pam_sim.pwl import PiecewiseLinear

X, V, ZETA, P = range(4)


@dataclass(frozen=True, kw_only=True)
class SinglePamParams:
    """Physical parameters of the `single_pam` rig (plant.params)."""

    nominal_length_m: float = param("m; l0 of Eq. 1 (MXAM-40: 305 mm)", gt=0.0)
    initial_radius_m: float = param("m; r0 of Eq. 1 (MXAM-40: 40 mm inner diameter)", gt=0.0)
    initial_braid_angle_rad: float = param(
        "rad; theta0 of Eq. 1 (not in the paper); below the neutral angle 54.7 deg (0.9553 rad)", gt=0.0
    )
    mass_kg: float = param("kg; M of Eq. 2", gt=0.0)
    load_force_n: float = param("N; F_L of Eq. 2", ge=0.0)
    table_pressure_pa: tuple[float, ...] = param("Pa; breakpoints of the S, D and friction tables")
    spring_n_per_m: tuple[float, ...] = param("N/m; elastic S(P) (Eq. 4)")
    damping_inflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P) while contracting (Eq. 3)")
    damping_deflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P) while extending (Eq. 3)")
    friction_n: tuple[float, ...] = param("N; braid friction F_c(P) of the Dahl element")
    presliding_m: float = param("m; Dahl presliding displacement delta", gt=0.0)
    regulator_time_constant_s: float = param("s; first-order lag of the pressure regulator", gt=0.0)

    def validate(self, prefix: str) -> None:
        check_braid_angle(f"{prefix}.initial_braid_angle_rad", self.initial_braid_angle_rad)
        for name in ("spring_n_per_m", "damping_inflation_n_s_per_m", "damping_deflation_n_s_per_m", "friction_n"):
            values = getattr(self, name)
            if any(v <= 0.0 for v in values):
                raise ConfigError(f"{prefix}.{name}", "must be positive everywhere (unphysical otherwise)")


class SinglePamModel:
    """CFTOC paper Eq. 1-2 with PWL S(P), D(P) and a Dahl friction hysteresis."""

    outputs = ("contraction",)
    chambers = ("muscle",)

    def __init__(self, params: SinglePamParams, prefix: str = "plant.params") -> None:
        self.params = params
        tan0 = math.tan(params.initial_braid_angle_rad)
        sin0 = math.sin(params.initial_braid_angle_rad)
        self.a = 3.0 / tan0**2
        self.b = 1.0 / sin0**2
        self.area_m2 = math.pi * params.initial_radius_m**2
        ps = params.table_pressure_pa
        self.spring = PiecewiseLinear(ps, params.spring_n_per_m, f"{prefix}.spring_n_per_m")
        self.damping_inflation = PiecewiseLinear(
            ps, params.damping_inflation_n_s_per_m, f"{prefix}.damping_inflation_n_s_per_m"
        )
        self.damping_deflation = PiecewiseLinear(
            ps, params.damping_deflation_n_s_per_m, f"{prefix}.damping_deflation_n_s_per_m"
        )
        self.friction = PiecewiseLinear(ps, params.friction_n, f"{prefix}.friction_n")
        if params.load_force_n >= self.friction(0.0):
            raise ConfigError(f"{prefix}.friction_n", "friction at 0 Pa must exceed the load to hold it at rest")

    def output_range(self) -> tuple[tuple[float, float], ...]:
        """Where Eq. 1 holds: contraction below the muscle's largest (its zero force), extension above -l0."""
        p = self.params
        return ((-p.nominal_length_m, max_contraction_m(p.nominal_length_m, p.initial_braid_angle_rad)),)

    def pressure_covered(self) -> tuple[str, float]:
        """The S, D and friction tables' last breakpoint: above it they would be held flat."""
        return "table_pressure_pa", self.params.table_pressure_pa[-1]

    def contractile_force(self, pressure_pa: float, contraction_m: float) -> float:
        """CFTOC paper Eq. 1; a muscle only pulls, so the force is clipped at zero."""
        ratio = 1.0 - contraction_m / self.params.nominal_length_m
        force = self.area_m2 * pressure_pa * (self.a * ratio * ratio - self.b)
        return force if force > 0.0 else 0.0

    def initial_state(self) -> np.ndarray:
        """At rest at x = 0, P = 0: friction holds the load (zeta = -F_L / F_c(0))."""
        zeta = -self.params.load_force_n / self.friction(0.0)
        return np.array([0.0, 0.0, zeta, 0.0])

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """One semi-implicit step: exact regulator lag, implicit damping and Dahl state.

        The velocity pole -D/M is near -1e4 1/s (heavy muscle damping, light mass), so the
        damping term is taken implicitly; the step then only has to resolve the slow
        (about 1 s) and presliding dynamics.
        """
        p = self.params
        x, v, zeta, pressure = float(state[X]), float(state[V]), float(state[ZETA]), float(state[P])
        pressure += (float(command_pa[0]) - pressure) * (1.0 - math.exp(-dt / p.regulator_time_constant_s))
        zeta = (zeta + dt * v / p.presliding_m) / (1.0 + dt * abs(v) / p.presliding_m)
        damping = self.damping_inflation(pressure) if v >= 0.0 else self.damping_deflation(pressure)
        force = (
            self.contractile_force(pressure, x)
            - p.load_force_n
            - self.spring(pressure) * x
            - self.friction(pressure) * zeta
        )
        v = (v + dt * force / p.mass_kg) / (1.0 + dt * damping / p.mass_kg)
        x += dt * v
        return np.array([x, v, zeta, pressure])

    def advance(self, state: np.ndarray, command_pa: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """`steps` fine steps with the command held, in plain floats (the hot loop).

        The S, D and friction tables share their breakpoints (`table_pressure_pa`), so one bisection
        per fine step finds the segment of all of them; each value is then `PiecewiseLinear.__call__`'s
        own expression, clamps included (the same bits: `test/pam_sim/test_model_advance.py`)."""
        p = self.params
        x, v, zeta, pressure = float(state[X]), float(state[V]), float(state[ZETA]), float(state[P])
        command = float(command_pa[0])
        lag = 1.0 - math.exp(-dt / p.regulator_time_constant_s)
        presliding, load, mass = p.presliding_m, p.load_force_n, p.mass_kg
        length, area, a, b = p.nominal_length_m, self.area_m2, self.a, self.b
        xs = self.spring.xs
        first, last = xs[0], xs[-1]
        tables = (self.spring, self.damping_inflation, self.damping_deflation, self.friction)
        (s_y, s_k), (di_y, di_k), (dd_y, dd_k), (f_y, f_k) = ((t.ys, t._slopes) for t in tables)
        for _ in range(steps):
            pressure += (command - pressure) * lag
            zeta = (zeta + dt * v / presliding) / (1.0 + dt * abs(v) / presliding)
            if pressure <= first:
                spring, damping_in, damping_de, friction = s_y[0], di_y[0], dd_y[0], f_y[0]
            elif pressure >= last:
                spring, damping_in, damping_de, friction = s_y[-1], di_y[-1], dd_y[-1], f_y[-1]
            else:
                i = bisect_right(xs, pressure) - 1
                offset = pressure - xs[i]
                spring, friction = s_y[i] + s_k[i] * offset, f_y[i] + f_k[i] * offset
                damping_in, damping_de = di_y[i] + di_k[i] * offset, dd_y[i] + dd_k[i] * offset
            damping = damping_in if v >= 0.0 else damping_de
            ratio = 1.0 - x / length  # contractile_force
            contraction = area * pressure * (a * ratio * ratio - b)
            force = (contraction if contraction > 0.0 else 0.0) - load - spring * x - friction * zeta
            v = (v + dt * force / mass) / (1.0 + dt * damping / mass)
            x += dt * v
        return np.array([x, v, zeta, pressure])

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, velocity, effort, _ = self.measured_floats(state)
        return np.array(position), np.array(velocity), np.array(effort)

    def measured_floats(self, state: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
        """(position, velocity, effort, chamber pressures) as lists: the plant's per-tick read."""
        x, v, _, pressure = state.tolist() if type(state) is np.ndarray else (float(s) for s in state)
        return [x], [v], [self.contractile_force(pressure, x)], [pressure]

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[P]])

    def static_contraction(self, pressure_pa: float, zeta: float) -> float:
        """Equilibrium x of Eq. 2 at pressure P with the friction state held at `zeta` (scipy)."""
        from scipy.optimize import brentq

        p = self.params

        def residual(x: float) -> float:
            return (
                self.contractile_force(pressure_pa, x)
                - p.load_force_n
                - self.spring(pressure_pa) * x
                - self.friction(pressure_pa) * zeta
            )

        return float(brentq(residual, -0.05, p.nominal_length_m * 0.6))


@plant_model("single_pam")
def build(plant_section: Mapping[str, Any]) -> SinglePamModel:
    """Entry point: the `single_pam` model from the rig's `plant` section."""
    return SinglePamModel(load_section(SinglePamParams, plant_section.get("params"), "plant.params"))
