"""Planning + fuzzy ESO + barrier-Lyapunov backstepping for force control: fuzzy-ESO paper (law `fuzzy_eso_blf`).

| fuzzy-ESO paper | here |
|---|---|
| Eq. 8: F_d from F_nd and the load's inertia | `planned_force` (gravity sits inside the identified map, see below) |
| Eq. 9 / 42: direct inverse hysteresis model F_d -> p_d | `pam_control.hysteresis.DirectInverseHysteresis` |
| Eq. 11: fuzzy ESO on x1 = p only (x2 = p', x_e = lumped disturbance) | `FuzzyEso` |
| Eq. 20-21: virtual control alpha, control u | `FuzzyEsoBlf.compute` |
| Eq. 22: adaptive law of the fuzzy weights | `FuzzyEsoBlf.compute`, the `theta` update |
| Eq. 45: the comparison PID | `law: pressure_pid` (same planner) |
| Eq. 47: 11 Gaussian memberships per input, centres 5, 4, .., -5 | `fuzzy_basis` |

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
from pam_control.hysteresis import DirectInverseHysteresis, InverseHysteresisConfig, contact_force
from pam_control.laws import control_law
from pam_interfaces.config import load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference
from pam_interfaces.units import PA_PER_BAR

CENTRES = 6.0 - np.arange(1, 12)  # Eq. 47: exp(-(x - 6 + i)^2 / 2), i = 1..11


def fuzzy_basis(x1: float, x2: float) -> np.ndarray:
    """phi(x1, x2) of Lemma 1 with the Eq. 47 memberships, one rule per centre pair."""
    strengths = np.exp(-0.5 * (x1 - CENTRES) ** 2) * np.exp(-0.5 * (x2 - CENTRES) ** 2)
    total = strengths.sum()
    return strengths / total if total > 1e-300 else np.full(len(CENTRES), 1.0 / len(CENTRES))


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
    """F_nd -> F_d (Eq. 8) -> p_d (Eq. 9), with filtered derivatives of p_d."""

    def __init__(self, config: PlannerConfig, period_s: float) -> None:
        self.config = config
        self.dt = period_s
        self.inverse = DirectInverseHysteresis(config.inverse_hysteresis)
        self.inverse.reset(0.0)
        self.last_velocity: float | None = None
        self.acceleration = 0.0
        self.p_d: float | None = None
        self.p_d_rate = 0.0
        self.p_d_accel = 0.0

    def step(self, force_ref_n: float, piston_velocity: float) -> tuple[float, float, float]:
        c, dt = self.config, self.dt
        if self.last_velocity is not None:
            raw = (piston_velocity - self.last_velocity) / dt
            self.acceleration += dt / (c.acceleration_filter_s + dt) * (raw - self.acceleration)
        self.last_velocity = piston_velocity
        # the inverse model knows forces >= 0 only, clipped as in its identification
        # (`pam_control.hysteresis.contact_force`): a negative F_d would drive its play operators
        # below anything identified and leave them there
        force = float(contact_force(force_ref_n + c.moving_mass_kg * self.acceleration))
        p_d = max(self.inverse(force), 0.0)  # gauge pressure
        if self.p_d is not None:
            alpha = dt / (c.rate_filter_s + dt)
            rate = self.p_d_rate + alpha * ((p_d - self.p_d) / dt - self.p_d_rate)
            self.p_d_accel += alpha * ((rate - self.p_d_rate) / dt - self.p_d_accel)
            self.p_d_rate = rate
        self.p_d = p_d
        return p_d, self.p_d_rate, self.p_d_accel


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


class FuzzyEso:
    """Eq. 11, stepped by forward Euler at the control period."""

    def __init__(self, lambda0: float, a: float, b: float, c: float) -> None:
        self.l0, self.a, self.b, self.c = lambda0, a, b, c
        self.x1 = self.x2 = self.xe = 0.0

    def reset(self, x1: float) -> None:
        self.x1, self.x2, self.xe = x1, 0.0, 0.0

    def step(self, x1: float, u: float, fuzzy: float, dt: float) -> None:
        e = x1 - self.x1
        l0 = self.l0
        d1 = self.x2 + 3.0 * l0 * e
        d2 = self.a * u - self.b * self.x2 - self.c * x1 + fuzzy + self.xe + 3.0 * l0 * l0 * e
        de = l0**3 * e
        self.x1 += dt * d1
        self.x2 += dt * d2
        self.xe += dt * de


class FuzzyEsoBlf:
    """The proposed law of the fuzzy-ESO paper."""

    def __init__(self, config: FuzzyEsoBlfConfig, period_s: float) -> None:
        self.config = config
        self.dt = period_s
        p = config.planner
        self.planner = Planner(p, period_s)
        self.eso = FuzzyEso(config.lambda0, p.valve_a, p.valve_b, p.valve_c)
        self.theta = np.zeros(len(CENTRES))
        self.u = 0.0
        self.violations = {"z1": 0, "z2": 0}
        self.margin = {"z1": math.inf, "z2": math.inf}
        self.estimation_error_sq = 0.0
        self.steps = 0

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Bumpless: the observer starts at the measured pressure, u at the applied one."""
        p = self.config.planner
        self.eso.reset(float(measurement.pressure_pa[0]) / PA_PER_BAR)
        self.u = float(applied_pa[0]) / PA_PER_BAR * p.valve_c / p.valve_a

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        c, p = self.config, self.config.planner
        x1 = float(measurement.pressure_pa[0]) / PA_PER_BAR
        y_d, yd_rate, yd_accel = self.planner.step(float(reference.position[0]), float(measurement.velocity[1]))
        phi = fuzzy_basis(x1, self.eso.x2)
        fuzzy = float(self.theta @ phi)  # th^' phi, used twice below (theta changes only at the end)
        self.eso.step(x1, self.u, fuzzy, self.dt)
        x2, xe, x1_hat = self.eso.x2, self.eso.xe, self.eso.x1
        z1 = x1 - y_d
        self._monitor("z1", z1, c.mb1)
        g1 = c.mb1**2 - z1 * z1
        if g1 <= 0.0:
            z1 = math.copysign(0.999 * c.mb1, z1)
            g1 = c.mb1**2 - z1 * z1
        alpha = -c.k1 * z1 - 0.5 * (c.zeta11 + c.zeta12) * z1 / g1 + yd_rate  # Eq. 20
        dalpha_dx1 = -c.k1 - 0.5 * (c.zeta11 + c.zeta12) * (c.mb1**2 + z1 * z1) / g1**2
        z2 = x2 - alpha
        self._monitor("z2", z2, c.mb2)
        g2 = c.mb2**2 - z2 * z2
        if g2 <= 0.0:
            z2 = math.copysign(0.999 * c.mb2, z2)
            g2 = c.mb2**2 - z2 * z2
        u = (
            -c.k2 * z2
            + p.valve_b * x2
            + p.valve_c * x1
            - fuzzy
            - xe
            - 3.0 * c.lambda0**2 * (x1 - x1_hat)
            + dalpha_dx1 * x2
            - dalpha_dx1 * yd_rate
            + yd_accel
            - g2 * z2 / (2.0 * c.zeta11)
            - 0.5 * c.zeta21 * dalpha_dx1**2 * z2 / g2
            - 0.5 * c.zeta22 * z2 / g2
        ) / p.valve_a  # Eq. 21
        self.theta += self.dt * (c.sigma_theta * z2 / g2 * phi - c.sigma_theta * c.varsigma_theta * self.theta)
        self.u = min(max(u, c.u_min), c.u_max)
        self.steps += 1
        self.estimation_error_sq += (x1 - x1_hat) ** 2
        return np.array([self.u * p.valve_a / p.valve_c * PA_PER_BAR])

    def _monitor(self, name: str, value: float, bound: float) -> None:
        self.margin[name] = min(self.margin[name], bound - abs(value))
        if abs(value) >= bound:
            self.violations[name] += 1

    def report(self) -> dict[str, str]:
        rms = math.sqrt(self.estimation_error_sq / self.steps) if self.steps else math.nan
        return {
            "violations_z1": str(self.violations["z1"]),
            "violations_z2": str(self.violations["z2"]),
            "min_margin_z1_bar": f"{self.margin['z1']:.4g}",
            "min_margin_z2_bar_s": f"{self.margin['z2']:.4g}",
            "observer_rms_error_bar": f"{rms:.4g}",
        }


class FuzzyEsoBlfKernel(FuzzyEsoBlf):
    """`FuzzyEsoBlf` whose tick runs as the numba kernel `fuzzy_eso_kernel.fuzzy_eso_blf_tick`.

    The law's state lives in the kernel's arrays (`state`, and `plays` and `theta`, views of its
    `work` array), read back by `report`; the reference class stays the pure-Python definition.
    The inherited `eso`, `planner` and `u` are NOT updated (they keep their start values; read
    `state[fuzzy_eso_kernel.STATE.index("u")]` etc.), and `violations`, `margin`, `steps` only at
    `report()`.
    """

    def __init__(self, config: FuzzyEsoBlfConfig, period_s: float) -> None:
        from pam_control.laws import fuzzy_eso_kernel as kernel

        super().__init__(config, period_s)
        self._tick = compiled(kernel.fuzzy_eso_blf_tick)
        self._index = {name: i for i, name in enumerate(kernel.STATE)}
        c, p, inverse = config, config.planner, self.planner.inverse
        named = {
            "dt": period_s,
            "acceleration_filter_s": p.acceleration_filter_s,
            "moving_mass_kg": p.moving_mass_kg,
            "rate_filter_s": p.rate_filter_s,
            "k_h": inverse.config.k_h,
            "k1": c.k1,
            "k2": c.k2,
            "mb1": c.mb1,
            "mb2": c.mb2,
            "mb1_sq": c.mb1**2,
            "mb2_sq": c.mb2**2,
            "zeta11": c.zeta11,
            "zeta12": c.zeta12,
            "zeta21": c.zeta21,
            "zeta22": c.zeta22,
            "lambda0": c.lambda0,
            "lambda0_sq": c.lambda0**2,
            "lambda0_cube": c.lambda0**3,
            "sigma_theta": c.sigma_theta,
            "varsigma_theta": c.varsigma_theta,
            "u_min": c.u_min,
            "u_max": c.u_max,
            "valve_a": p.valve_a,
            "valve_b": p.valve_b,
            "valve_c": p.valve_c,
            "two": 2.0,
        }
        self._constants = np.array([float(named[name]) for name in kernel.CONSTANTS])
        plays = inverse.plays  # the Planner reset it to 0: it has a last input
        last = {"has_play_last": 0.0} if plays._last is None else {"has_play_last": 1.0, "play_last": plays._last}
        start = {**last, "margin_z1": math.inf, "margin_z2": math.inf}
        self.state = np.array([start.get(name, 0.0) for name in kernel.STATE])
        self._sizes = (len(plays.r), len(inverse.poly), len(CENTRES))
        layout = kernel.work_layout(*self._sizes)
        self._work = np.zeros(layout["centres"].stop)
        arrays = {"plays": plays.state, "theta": self.theta, "thresholds": plays.r, "poly": inverse.poly}
        arrays |= {"weights": inverse.weights, "centres": CENTRES}
        for name, values in arrays.items():
            self._work[layout[name]] = values
        self.plays, self.theta = self._work[layout["plays"]], self._work[layout["theta"]]  # views: the kernel's
        # on copies: numba loads (or compiles) the machine code at a signature's first call; see
        # pam_sim.kernels.WARM_UP (realtime: not on the first ticks)
        self._tick(self.state.copy(), self._constants, self._work.copy(), *self._sizes, 1e5, 0.0, 0.0)

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        p, i = self.config.planner, self._index
        self.state[i["x1"]] = float(measurement.pressure_pa[0]) / PA_PER_BAR
        self.state[i["x2"]] = self.state[i["xe"]] = 0.0
        self.state[i["u"]] = float(applied_pa[0]) / PA_PER_BAR * p.valve_c / p.valve_a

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
        state, i = self.state, self._index
        self.violations = {"z1": int(state[i["violations_z1"]]), "z2": int(state[i["violations_z2"]])}
        self.margin = {"z1": float(state[i["margin_z1"]]), "z2": float(state[i["margin_z2"]])}
        self.estimation_error_sq, self.steps = float(state[i["estimation_error_sq"]]), int(state[i["steps"]])
        return super().report()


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
