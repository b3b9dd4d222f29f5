"""LQR on the linearised dual-PAM arm with nonlinear feed-forward: dual-PAM paper Eq. 26-30 (law `lqr`).

    p = p_ff(theta) - K (x - x*),   x = [theta1, theta2, theta1', theta2']

- Design model: the rig's nonlinear arm (`pam_sim.models.dual_pam_arm`), linearised at the
  target by `linearize` (Eq. 26-28, re-derived in joint angles), used at configure time only.
- K: a *discrete* design -- (A, B) discretised with a zero-order hold at the control period
  (matrix exponential), then scipy's `solve_discrete_are` with Q, R from the YAML.
- p_ff(theta): the pressures that hold the arm at rest at the measured angles (the
  nonlinear feed-forward terms G + sigma + b2 Lp - b3 Lp^2 of Eq. 29).
- `gains: paper` applies the published gains of Eq. 32 instead, on the paper's error
  e_q = [Lp1, Lp2, theta1, theta2, Lp1', Lp2', theta1', theta2'] - target, as Eq. 29 does:
  p_i [bar] = p_ff,i - K_i e_q / lambda_i with lambda_i = f1 - sp1 L_i - sp3 L_i^2 (Eq. 23).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference

PAPER_K1 = (-8.869, 0.038, 1.126, -0.301, -22.327, 0.031, 1.048, 0.048)  # dual-PAM paper Eq. 32
PAPER_K2 = (0.117, -0.529, -0.375, 1.773, 0.076, -0.235, 0.005, 1.007)


@dataclass(frozen=True, kw_only=True)
class LqrConfig:
    """A `controllers.<name>` block with `law: lqr`."""

    law: str = param("lqr")
    target_rad: tuple[float, ...] = param("rad; [theta1*, theta2*], the operating point")
    q_diag: tuple[float, ...] = param("Q diagonal for [th1, th2, th1', th2'] (SI)", default=[1.0, 1.0, 0.1, 0.1])
    r_diag: tuple[float, ...] = param("R diagonal for [p1, p2] in bar^2 (scaled to Pa inside)",
                                      default=[1.0, 1.0])
    gains: str = param("designed (Riccati) or paper (Eq. 32)", default="designed", choices=("designed", "paper"))

    def validate(self, prefix: str) -> None:
        if len(self.target_rad) != 2:
            raise ConfigError(f"{prefix}.target_rad", "needs [theta1, theta2]")
        if len(self.q_diag) != 4 or any(q < 0 for q in self.q_diag):
            raise ConfigError(f"{prefix}.q_diag", "needs 4 entries >= 0")
        if len(self.r_diag) != 2 or any(r <= 0 for r in self.r_diag):
            raise ConfigError(f"{prefix}.r_diag", "needs 2 entries > 0")


def discretize(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (python-control's c2d 'zoh'), via one matrix exponential."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    phi = expm(block * period_s)
    return phi[:n, :n], phi[:n, n:]


def dlqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K of u = -K x."""
    p = solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


class LqrLaw:
    """Eq. 29 with a designed or the published gain."""

    def __init__(self, config: LqrConfig, model: Any, period_s: float) -> None:
        self.config = config
        self.model = model
        self.target = np.array([*config.target_rad, 0.0, 0.0])
        a, b, self.u_target = model.linearize(np.array(config.target_rad))
        self.a, self.b = a, b
        ad, bd = discretize(a, b, period_s)
        scale = np.diag([1e-5, 1e-5])  # R is given per bar^2; u is in Pa
        r = scale @ np.diag(config.r_diag) @ scale
        self.k = dlqr(ad, bd, np.diag(config.q_diag), r)
        self.closed_loop_poles = np.linalg.eigvals(ad - bd @ self.k)
        if config.gains == "paper":
            self.paper_k = np.array([PAPER_K1, PAPER_K2])
            self.lambdas = np.array([law.f1 - law.s1 * length - law.s3 * length**2
                                     for law, length in zip(model.muscles, model.lengths, strict=True)])
            self.paper_target = np.array([model.muscle_length(0, self.target[0]),
                                          model.muscle_length(1, self.target[1]), *self.target[:2], 0, 0, 0, 0])

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """State feedback with a static feed-forward: nothing to initialise."""

    def feedforward(self, theta: np.ndarray) -> np.ndarray:
        try:
            return self.model.equilibrium_pressures(theta)
        except ValueError:  # a pose no muscle can hold: hold the target's pressures instead
            return self.u_target.copy()

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        theta, omega = measurement.position[:2], measurement.velocity[:2]
        ff = self.feedforward(theta)
        if self.config.gains == "paper":
            state = np.array([*measurement.position[2:4], *theta, *measurement.velocity[2:4], *omega])
            return ff - (self.paper_k @ (state - self.paper_target)) / self.lambdas * 1e5
        error = np.array([*theta, *omega]) - self.target
        return ff - self.k @ error


def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> LqrLaw:
    """Entry point: the design model is the rig's own plant model, built at configure time only."""
    from pam_sim.models import build_model

    config = load_section(LqrConfig, block, prefix)
    model = build_model(parameters.get("plant", {}))
    if not hasattr(model, "linearize") or len(rig.chambers) != 2:
        raise ConfigError(f"{prefix}.law", f"lqr needs a plant model with a linearisation and two chambers; "
                                           f"rig '{rig.name}' ({type(model).__name__}) has none")
    try:
        return LqrLaw(config, model, rig.timing.period_s)
    except ValueError as err:
        raise ConfigError(f"{prefix}.target_rad", str(err)) from None
