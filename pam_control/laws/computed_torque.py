"""Computed torque + PID for the antagonistic ankle: CoRAnT paper Eq. 3-6 (law `computed_torque_pid`).

    u = dp = (I_l thd'' + alpha th + beta th' + tau_g(th) + v) / (delta + sigma th')     (Eq. 6)
    v = kP e + kV e' + kI int(e),   e = thd - th                                         (PID)
    p_b = p0 + dp, p_t = p0 - dp                                                          (Eq. 3)

| paper symbol | here |
|---|---|
| alpha = 2 r^2 (k0 + k1 p0) (Eq. 5a) | `alpha` |
| beta = r^2 [b0b + b0t + p0 (b1b + b1t)] (Eq. 5b) | `beta` |
| delta = 2 r f1 - k1 r^2 pi/3 (Eq. 5c) | `delta` |
| sigma = r^2 (b1t - b1b) (Eq. 5d), switched online | `sigma(th')`: th' > 0 -> biceps inflates |
| Table 2 kP, kV, kI | `kp_n_m_per_rad`, `kv_n_m_s_per_rad`, `ki_n_m_per_rad_s` |

Table 2 printed "bar/deg"; v is added to torques in Eq. 6, and read in SI (N m/rad) the
gains put the closed-loop error pole at kP/kV = 14.7 rad/s: 15 deg decays to 0.4 deg in
0.25 s, the paper's "below 0.4 deg after 0.28 s". `compensation: false` gives the paper's
Fig. 6 ablation (PID alone, scaled by 1/delta). The integrator is clamped (anti-windup),
the error derivative filtered, dp clamped so p_b, p_t stay in [0, p_cap].

Start and switches: on its first activation (no command computed yet) the integral starts
at zero, as a PID does; the bumpless reset (integral chosen to reproduce the applied dp)
is for later resets only: a switch (standby -> active) or a re-activation. At t = 0 the
regulator applies the vent pressure [0, 0], and a bumpless start from it would set the
integral to -tau_g / kI (clamped at -0.5 rad s): -0.6 N m, about 1.1 deg of offset at
kP = 30.1 that kI = 1.2 would take ~25 s to unwind.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.laws import control_law
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference


@dataclass(frozen=True, kw_only=True)
class ComputedTorqueConfig:
    """A `controllers.<name>` block with `law: computed_torque_pid` (the law's own model of the joint)."""

    law: str = param("computed_torque_pid")
    compensation: bool = param("Eq. 6 nonlinear compensation on (false: PID alone, Fig. 6)", default=True)
    initial_pressure_pa: float = param("Pa; p0", gt=0.0)
    pulley_radius_m: float = param("m; r", gt=0.0)
    link_inertia_kg_m2: float = param("kg m^2; I_l (nominal)", gt=0.0)
    force_n_per_pa: float = param("N/Pa; f1 (Table 1)", gt=0.0)
    stiffness_n_per_m: float = param("N/m; k0", ge=0.0)
    stiffness_n_per_m_pa: float = param("N/(m Pa); k1", ge=0.0)
    damping_inflation_n_s_per_m: float = param("N s/m; b0i")
    damping_inflation_n_s_per_m_pa: float = param("N s/(m Pa); b1i")
    damping_deflation_n_s_per_m: float = param("N s/m; b0d")
    damping_deflation_n_s_per_m_pa: float = param("N s/(m Pa); b1d")
    gravity_torque_n_m: float = param("N m; tau_g(th) = this * cos(th), the nominal foot", default=0.0)
    kp_n_m_per_rad: float = param("N m/rad; kP (Table 2)", ge=0.0)
    kv_n_m_s_per_rad: float = param("N m s/rad; kV", ge=0.0)
    ki_n_m_per_rad_s: float = param("N m/(rad s); kI", ge=0.0)
    integral_limit_rad_s: float = param("rad s; anti-windup clamp of int(e)", default=0.5, gt=0.0)
    derivative_filter_s: float = param("s; first-order filter on e'", default=0.02, ge=0.0)
    pressure_cap_pa: float = param("Pa; neither chamber above this (paper: 5.7 bar)", gt=0.0)

    def validate(self, prefix: str) -> None:
        if self.initial_pressure_pa >= self.pressure_cap_pa:
            raise ConfigError(f"{prefix}.initial_pressure_pa", "must be below pressure_cap_pa")


class ComputedTorquePid:
    """CoRAnT paper Eq. 6 with a PID auxiliary input."""

    def __init__(self, config: ComputedTorqueConfig, period_s: float) -> None:
        self.config = config
        self.period_s = period_s
        c = config
        r, p0 = c.pulley_radius_m, c.initial_pressure_pa
        self.alpha = 2.0 * r * r * (c.stiffness_n_per_m + c.stiffness_n_per_m_pa * p0)  # Eq. 5a
        b0 = c.damping_inflation_n_s_per_m + c.damping_deflation_n_s_per_m
        b1 = c.damping_inflation_n_s_per_m_pa + c.damping_deflation_n_s_per_m_pa
        self.beta = r * r * (b0 + p0 * b1)  # Eq. 5b: one muscle inflates while the other deflates
        self.delta = 2.0 * r * c.force_n_per_pa - c.stiffness_n_per_m_pa * r * r * math.pi / 3.0  # Eq. 5c
        if self.delta <= 0.0:
            raise ConfigError("force_n_per_pa", f"delta of Eq. 5c is {self.delta:.3g} <= 0: no control authority")
        self.dp_max = min(c.pressure_cap_pa - p0, p0)
        self.integral = 0.0
        self.error_rate = 0.0
        self.started = False  # True once a command was computed: later resets are switches

    def sigma(self, omega: float) -> float:
        """Eq. 5d, switched online: th' > 0 means the biceps inflates and the triceps deflates."""
        c = self.config
        r2 = c.pulley_radius_m**2
        if omega >= 0.0:
            return r2 * (c.damping_deflation_n_s_per_m_pa - c.damping_inflation_n_s_per_m_pa)
        return r2 * (c.damping_inflation_n_s_per_m_pa - c.damping_deflation_n_s_per_m_pa)

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """First activation: integral 0. Later (a switch): bumpless, the integral reproduces the applied dp."""
        c = self.config
        self.error_rate = 0.0
        if not self.started:
            self.integral = 0.0
            return
        dp = 0.5 * float(applied_pa[0] - applied_pa[1])
        theta, omega = float(measurement.position[0]), float(measurement.velocity[0])
        feedforward = self._feedforward(theta, omega, 0.0) if c.compensation else 0.0
        v = dp * (self.delta + (self.sigma(omega) * omega if c.compensation else 0.0)) - feedforward
        self.integral = v / c.ki_n_m_per_rad_s if c.ki_n_m_per_rad_s > 0.0 else 0.0
        self.integral = max(-c.integral_limit_rad_s, min(c.integral_limit_rad_s, self.integral))

    def _feedforward(self, theta: float, omega: float, accel_ref: float) -> float:
        c = self.config
        return (
            c.link_inertia_kg_m2 * accel_ref
            + self.alpha * theta
            + self.beta * omega
            + c.gravity_torque_n_m * math.cos(theta)
        )

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        c, dt = self.config, self.period_s
        self.started = True
        theta, omega = float(measurement.position[0]), float(measurement.velocity[0])
        error = float(reference.position[0]) - theta
        raw_rate = float(reference.velocity[0]) - omega
        tf = c.derivative_filter_s
        self.error_rate = raw_rate if tf == 0.0 else (tf * self.error_rate + dt * raw_rate) / (tf + dt)
        candidate = max(-c.integral_limit_rad_s, min(c.integral_limit_rad_s, self.integral + error * dt))
        v = c.kp_n_m_per_rad * error + c.kv_n_m_s_per_rad * self.error_rate + c.ki_n_m_per_rad_s * candidate
        if c.compensation:
            dp = (self._feedforward(theta, omega, float(reference.acceleration[0])) + v) / (
                self.delta + self.sigma(omega) * omega
            )
        else:
            dp = v / self.delta
        if abs(dp) < self.dp_max or dp * error < 0.0:  # anti-windup: freeze while saturated
            self.integral = candidate
        dp = max(-self.dp_max, min(self.dp_max, dp))
        p0 = c.initial_pressure_pa
        return np.array([p0 + dp, p0 - dp])


@control_law("computed_torque_pid", "computed torque + PID (CoRAnT paper)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> ComputedTorquePid:
    """Entry point: the CoRAnT law; it needs a rig with two chambers (biceps, triceps)."""
    if len(rig.chambers) != 2:
        raise ConfigError(
            f"{prefix}.law",
            f"computed_torque_pid drives an antagonistic pair; rig '{rig.name}' has {len(rig.chambers)} chamber(s)",
        )
    config = load_section(ComputedTorqueConfig, block, prefix)
    try:
        return ComputedTorquePid(config, rig.timing.period_s)
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err.key}", err.problem) from None
