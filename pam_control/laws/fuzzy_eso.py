"""Planning + fuzzy ESO + barrier-Lyapunov backstepping for force control: fuzzy-ESO paper (law `fuzzy_eso_blf`).

| fuzzy-ESO paper | here (`fuzzy_eso_kernel`, the law's equations, unless named otherwise) |
|---|---|
| Eq. 8: F_d from F_nd and the load's inertia | `planned_pressure` (gravity sits inside the identified map, see below) |
| Eq. 9 / 42: inverse hysteresis, F_d -> p_d | `inverse_hysteresis`, `play_operators` (fit: `pam_control.hysteresis`) |
| Eq. 11: fuzzy ESO on x1 = p only (x2 = p', x_e = lumped disturbance) | `observer_step` (`FuzzyEso` here) |
| Eq. 20-21: virtual control alpha, control u | `virtual_control`, `control_input` |
| Eq. 22: adaptive law of the fuzzy weights | `adapt` |
| Eq. 45: the comparison PID | `law: pressure_pid` (`PressurePid`, same planner) |
| Eq. 47: 11 Gaussian memberships per input, centres 5, 4, .., -5 | `fuzzy_basis_into` (`fuzzy_basis` here) |

Units follow the paper: p in bar, u in valve-input units; the node receives and sends Pa,
with P* = (a / c) u bar as the cylinder plant expects. Readings of the extracted text:
- Eq. 8 is applied as F_d = F_nd + M chi'' (chi'' from the measured piston velocity): the
  inverse model is identified from contact force to pressure, so gravity and friction are
  already inside it (the paper's sign convention for F_n is not recoverable from the text).
- Eq. 21 is taken as the standard BLF backstepping law: u = (1/a)(-k2 z2 + b x2^ + c x1 -
  th^' phi - x_e^ - 3 l0^2 (x1 - x1^) + da/dx1 x2^ + da/dyd yd' + yd'' - (mb2^2 - z2^2) z2
  (2 z11) and the Young-inequality terms of Eq. 33-34: -(z21/2)(da/dx1)^2 z2 /
  (mb2^2 - z2^2) - (z22/2) z2 / (mb2^2 - z2^2)), and Eq. 22 as th^' = s_th (z2 / (mb2^2 - z2^2))
  phi - s_th c_th th^.
The force sensor is never an input: the law sees only the chamber pressure and the piston.
Constraint margins |z1| < m_b1, |z2| < m_b2 are checked every step and counted in `report()`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.compiled import compiled, kernel_path
from pam_control.hysteresis import InverseHysteresisConfig
from pam_control.laws import control_law
from pam_control.laws import fuzzy_eso_kernel as kernel
from pam_interfaces.config import load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference
from pam_interfaces.units import PA_PER_BAR

CENTRES = 6.0 - np.arange(1, 12)  # Eq. 47: exp(-(x - 6 + i)^2 / 2), i = 1..11


def fuzzy_basis(x1: float, x2: float) -> np.ndarray:
    """phi(x1, x2) of Lemma 1 with the Eq. 47 memberships, one rule per centre pair (`fuzzy_eso_kernel`)."""
    n = len(CENTRES)
    work = [*CENTRES.tolist(), *[0.0] * n]  # the centres, then phi
    kernel.fuzzy_basis_into(work, 0, n, n, x1, x2)
    return np.array(work[n:])


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Planning shared by the proposed law and its PID comparison."""

    valve_a: float = param("a^ of Eq. 4 (identified: 701.8)", gt=0.0)
    valve_b: float = param("b^ (108.6)", gt=0.0)
    valve_c: float = param("c^ (730.3)", gt=0.0)
    moving_mass_kg: float = param("kg; M of Eq. 8", ge=0.0)
    acceleration_filter_s: float = param("s; filter of chi'' for Eq. 8", default=0.01, gt=0.0)
    rate_filter_s: float = param("s; filter of the planned p_d derivatives", default=0.005, gt=0.0)
    inverse_hysteresis: InverseHysteresisConfig = param("Eq. 9 parameters (from identify_hysteresis)")


class Planner:
    """F_nd -> F_d (Eq. 8) -> p_d (Eq. 9), with filtered derivatives of p_d (`fuzzy_eso_kernel.planned_pressure`
    on the planner's part of the kernel's arrays).

    The inverse model knows forces >= 0 only, clipped as in its identification
    (`pam_control.hysteresis.contact_force`): a negative F_d would drive its play operators below
    anything identified and leave them there."""

    def __init__(self, config: PlannerConfig, period_s: float) -> None:
        self.config = config
        self.dt = period_s
        self._state, self._constants, self._work, self._sizes = kernel_arrays(config, period_s)

    def step(self, force_ref_n: float, piston_velocity: float) -> tuple[float, float, float]:
        """(p_d [bar], p_d' [bar/s], p_d'' [bar/s^2]) for the force reference [N] and the piston velocity [m/s]."""
        state, constants, work, (n_plays, n_poly, n_rules) = self._state, self._constants, self._work, self._sizes
        return kernel.planned_pressure(state, constants, work, n_plays, n_poly, n_rules, force_ref_n, piston_velocity)


@dataclass(frozen=True, kw_only=True)
class FuzzyEsoBlfConfig:
    """A `controllers.<name>` block with `law: fuzzy_eso_blf` (gains of Experiment 1 by default)."""

    law: str = param("fuzzy_eso_blf")
    planner: PlannerConfig = param("planning: Eq. 8-9")
    k1: float = param("Eq. 20", default=7.0, gt=0.0)
    k2: float = param("Eq. 21", default=10.0, gt=0.0)
    mb1: float = param("bar; barrier on z1 = p - p_d", default=2.5, gt=0.0)
    mb2: float = param("bar/s; barrier on z2 = x2^ - alpha", default=4.0, gt=0.0)
    zeta11: float = param("zeta_{1,1}", default=0.1, gt=0.0)
    zeta12: float = param("zeta_{1,2}", default=0.1, gt=0.0)
    zeta21: float = param("zeta_{2,1}", default=0.1, gt=0.0)
    zeta22: float = param("zeta_{2,2}", default=1.0, gt=0.0)
    lambda0: float = param("1/s; ESO bandwidth", default=90.0, gt=0.0)
    sigma_theta: float = param("adaptation gain sigma_theta", default=1.0, gt=0.0)
    varsigma_theta: float = param("sigma-modification varsigma_theta", default=2.0, ge=0.0)
    u_min: float = param("valve units; lowest input", default=0.0)
    u_max: float = param("valve units; highest input", default=4.0)


def kernel_arrays(
    planner: PlannerConfig, period_s: float, law: FuzzyEsoBlfConfig | None = None
) -> tuple[Any, Any, Any, tuple[int, int, int]]:
    """(state, constants, work, sizes) of `fuzzy_eso_kernel` as lists, at rest: the planner's entries from
    `planner`, the law's from `law` (None: a planner alone, the law's entries 0)."""
    inverse = planner.inverse_hysteresis
    named = {
        "dt": period_s,
        "acceleration_filter_s": planner.acceleration_filter_s,
        "moving_mass_kg": planner.moving_mass_kg,
        "rate_filter_s": planner.rate_filter_s,
        "k_h": inverse.k_h,
        "valve_a": planner.valve_a,
        "valve_b": planner.valve_b,
        "valve_c": planner.valve_c,
        "two": 2.0,
    }
    if law is not None:
        c = law
        named |= {"k1": c.k1, "k2": c.k2, "mb1": c.mb1, "mb2": c.mb2, "mb1_sq": c.mb1**2, "mb2_sq": c.mb2**2}
        named |= {"zeta11": c.zeta11, "zeta12": c.zeta12, "zeta21": c.zeta21, "zeta22": c.zeta22}
        named |= {"lambda0": c.lambda0, "lambda0_sq": c.lambda0**2, "lambda0_cube": c.lambda0**3}
        named |= {"sigma_theta": c.sigma_theta, "varsigma_theta": c.varsigma_theta, "u_min": c.u_min, "u_max": c.u_max}
    constants = [float(named.get(name, 0.0)) for name in kernel.CONSTANTS]
    # the planner starts as `DirectInverseHysteresis.reset(0.0)` leaves it: every play at 0 (r_i >= 0)
    start = {"has_play_last": 1.0, "play_last": 0.0, "margin_z1": math.inf, "margin_z2": math.inf}
    state = [start.get(name, 0.0) for name in kernel.STATE]
    sizes = (len(inverse.thresholds), len(inverse.poly), len(CENTRES))
    arrays = {"plays": [0.0] * sizes[0], "theta": [0.0] * sizes[2], "thresholds": inverse.thresholds}
    arrays |= {"poly": inverse.poly, "weights": inverse.weights, "centres": CENTRES.tolist()}
    arrays |= {"powers": [0.0] * sizes[1], "phi": [0.0] * sizes[2]}  # a tick's scratch space
    work = [float(v) for name in kernel.WORK for v in arrays[name]]
    return state, constants, work, sizes


class FuzzyEso:
    """Eq. 11, stepped by forward Euler (`fuzzy_eso_kernel.observer_step`)."""

    def __init__(self, lambda0: float, a: float, b: float, c: float) -> None:
        named = {"lambda0": lambda0, "lambda0_cube": lambda0**3, "valve_a": a, "valve_b": b, "valve_c": c}
        self._constants = [float(named.get(name, 0.0)) for name in kernel.CONSTANTS]
        self.x1 = self.x2 = self.xe = 0.0

    def reset(self, x1: float) -> None:
        self.x1, self.x2, self.xe = x1, 0.0, 0.0

    def step(self, x1: float, u: float, fuzzy: float, dt: float) -> None:
        self._constants[kernel._DT] = dt
        self.x1, self.x2, self.xe = kernel.observer_step(self.x1, self.x2, self.xe, x1, u, fuzzy, self._constants)


class FuzzyEsoBlf:
    """The proposed law of the fuzzy-ESO paper: `fuzzy_eso_kernel`'s tick as plain Python, on its arrays
    (`state`, `_constants`, `_work`: lists here, numpy arrays in `FuzzyEsoBlfKernel`)."""

    def __init__(self, config: FuzzyEsoBlfConfig, period_s: float) -> None:
        self.config = config
        self.dt = period_s
        self.state, self._constants, self._work, self._sizes = kernel_arrays(config.planner, period_s, config)
        self._layout = kernel.work_layout(*self._sizes)
        self._tick = kernel.fuzzy_eso_blf_tick

    @property
    def theta(self) -> np.ndarray:
        """The adapted fuzzy weights th^ of Eq. 22 (a copy)."""
        return np.array(self._work[self._layout["theta"]])

    @property
    def violations(self) -> dict[str, int]:
        """Ticks with |z1| >= mb1 and |z2| >= mb2."""
        i = kernel.STATE.index
        return {"z1": int(self.state[i("violations_z1")]), "z2": int(self.state[i("violations_z2")])}

    @property
    def margin(self) -> dict[str, float]:
        """The smallest mb1 - |z1| [bar] and mb2 - |z2| [bar/s] so far."""
        i = kernel.STATE.index
        return {"z1": float(self.state[i("margin_z1")]), "z2": float(self.state[i("margin_z2")])}

    @property
    def steps(self) -> int:
        """Ticks computed."""
        return int(self.state[kernel._STEPS])

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Bumpless: the observer starts at the measured pressure, u at the applied one."""
        pressure, applied = float(measurement.pressure_pa[0]), float(applied_pa[0])
        kernel.fuzzy_eso_blf_reset(self.state, self._constants, pressure, applied)

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        n_plays, n_poly, n_rules = self._sizes
        return self._tick(
            self.state,
            self._constants,
            self._work,
            n_plays,
            n_poly,
            n_rules,
            float(measurement.pressure_pa[0]),
            float(reference.position[0]),
            float(measurement.velocity[1]),
        )

    def report(self) -> dict[str, str]:
        steps = self.steps
        rms = math.sqrt(self.state[kernel._ERROR_SQ] / steps) if steps else math.nan
        violations, margin = self.violations, self.margin
        return {
            "violations_z1": str(violations["z1"]),
            "violations_z2": str(violations["z2"]),
            "min_margin_z1_bar": f"{margin['z1']:.4g}",
            "min_margin_z2_bar_s": f"{margin['z2']:.4g}",
            "observer_rms_error_bar": f"{rms:.4g}",
        }


class FuzzyEsoBlfKernel(FuzzyEsoBlf):
    """`FuzzyEsoBlf` whose tick runs compiled by numba (`fuzzy_eso_kernel.fuzzy_eso_blf_tick`) on float64
    arrays: the same bits. The compiled in-process loop runs on this law's own arrays."""

    def __init__(self, config: FuzzyEsoBlfConfig, period_s: float) -> None:
        super().__init__(config, period_s)
        self.state = np.array(self.state, dtype=float)
        self._constants = np.array(self._constants, dtype=float)
        self._work = np.array(self._work, dtype=float)
        self._tick = compiled(kernel.fuzzy_eso_blf_tick)
        # on copies: numba loads (or compiles) the machine code at a signature's first call; see
        # pam_sim.kernels.WARM_UP (realtime: not on the first ticks)
        self._tick(self.state.copy(), self._constants, self._work.copy(), *self._sizes, 1e5, 0.0, 0.0)


@dataclass(frozen=True, kw_only=True)
class PressurePidConfig:
    """A `controllers.<name>` block with `law: pressure_pid`: the fuzzy-ESO paper's Eq. 45 PID."""

    law: str = param("pressure_pid")
    planner: PlannerConfig = param("planning: Eq. 8-9 (same as the proposed law)")
    kp: float = param("valve units per bar", default=0.2)
    ki: float = param("valve units per bar s", default=2.3)
    kd: float = param("valve units s per bar", default=1e-4)
    u_min: float = param("valve units", default=0.0)
    u_max: float = param("valve units", default=4.0)


class PressurePid:
    """u = kp e + ki int(e) + kd e', e = p_d - p (Eq. 45), on the planned pressure; anti-windup clamp."""

    def __init__(self, config: PressurePidConfig, period_s: float) -> None:
        self.config = config
        self.dt = period_s
        self.planner = Planner(config.planner, period_s)
        self.integral = 0.0
        self.last_error: float | None = None

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        p = self.config.planner
        u = float(applied_pa[0]) / PA_PER_BAR * p.valve_c / p.valve_a
        self.integral = u / self.config.ki if self.config.ki > 0 else 0.0

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        c, p = self.config, self.config.planner
        x1 = float(measurement.pressure_pa[0]) / PA_PER_BAR
        y_d, _, _ = self.planner.step(float(reference.position[0]), float(measurement.velocity[1]))
        error = y_d - x1
        rate = 0.0 if self.last_error is None else (error - self.last_error) / self.dt
        self.last_error = error
        candidate = self.integral + error * self.dt
        u = c.kp * error + c.ki * candidate + c.kd * rate
        if c.u_min < u < c.u_max or u * error < 0.0:
            self.integral = candidate
        u = min(max(u, c.u_min), c.u_max)
        return np.array([u * p.valve_a / p.valve_c * PA_PER_BAR])


@control_law(
    "fuzzy_eso_blf", "inverse-hysteresis planning + fuzzy ESO + barrier-Lyapunov backstepping (fuzzy-ESO paper)"
)
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> FuzzyEsoBlf:
    """The law; its tick compiled unless PAM_KERNEL=python (`pam_control.compiled`)."""
    law = FuzzyEsoBlfKernel if kernel_path() == "numba" else FuzzyEsoBlf
    return law(load_section(FuzzyEsoBlfConfig, block, prefix), rig.timing.period_s)


@control_law("pressure_pid", "PID on the chamber pressure, the fuzzy-ESO paper's comparison (Eq. 45)")
def build_pid(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> PressurePid:
    return PressurePid(load_section(PressurePidConfig, block, prefix), rig.timing.period_s)
