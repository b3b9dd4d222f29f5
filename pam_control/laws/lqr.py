"""LQR on the linearised dual-PAM arm with nonlinear feed-forward: dual-PAM paper Eq. 26-30 (law `lqr`).

    p = p_ff(theta) - K (x - x*),   x = [theta1, theta2, theta1', theta2']

- Design model: the law's own (block key `model`, the `dual_pam_arm` parameter schema; see
  `pam_control.laws` for why a law never reads `plant`), built with the equations of
  `pam_sim.models.dual_pam_arm` and linearised at the target by `linearize` (Eq. 26-28,
  re-derived in joint angles), used at configure time only.
- K: a *discrete* design -- (A, B) discretised with a zero-order hold at the control period
  (`pam_control.design.lti.zero_order_hold`), then `pam_control.design.lti.dlqr` with Q, R from the YAML.
- p_ff(theta): the pressures that hold the arm at rest at the measured angles (the
  nonlinear feed-forward terms G + sigma + b2 Lp - b3 Lp^2 of Eq. 29).

`gains: paper` applies the published gains of Eq. 32 instead, on the paper's error
e_q = [Lp1, Lp2, theta1, theta2, Lp1', Lp2', theta1', theta2'] - target. The paper is not
consistent about what they act on, so both readings of Eq. 29 are options (`paper_reading`):

- `pressure_bar` (default): p_i [bar] = p_ff,i - K_i e_q, no 1/lambda. At the paper's simulation
  conditions (1 kHz, near-ideal regulator: `config/dual_pam_arm_paper.yaml`) closed-loop poles
  -479, -22.1, -1.86, -0.70 1/s and 2 % settling in 4.2-5.8 s: the paper's Fig. 2. Unstable on
  the realistic rig: the -479 1/s pole needs a fast rate (100 and 125 Hz diverge even with a 1 ms
  regulator, 200 Hz settles) and no slew limit (its 20 bar/s diverges even at 1 kHz); a 30 ms
  regulator lag alone, at 1 kHz, still settles (4.3-6.0 s to 2 %).
- `force`: Eq. 29 as printed, p_i = (1/lambda_i)(-K_i e_q - G_i + ...), K e_q a force [N],
  lambda_i = f1 - sp1 L_i - sp3 L_i^2 (Eq. 23, ~141-151 N/bar). Slowest pole -0.29 1/s:
  11.9-15.9 s to 2 % even at the paper's conditions, three times its "within 5 s".

Why Eq. 32 cannot be checked as an LQR of the printed model: Eq. 26-28 as printed has
controllability rank 4 of 8, with f2 = 0 as printed and with f3 = 150.24 (`printed_model_rank`):
rows 3-4 of M'_f say theta_i'' = -Lp_i''/r with no input, so theta_i + Lp_i/r and its rate
never move. The -f2 printed in B3 (Eq. 27) must be -f3, the second muscle's pressure gain
(lambda_2 = f3 - ..., Eq. 23); Eq. 31's f2 = 0 is that muscle's offset, like f0. And
dp1 = sp0 = 76.79, dp2 = sp2 = -0.4716 look like copy slips. The designed gain
(`gains: designed`) is the one for the realistic rig (100 Hz, 30 ms regulator lag).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.design.lti import dlqr, zero_order_hold
from pam_control.laws import control_law, lqr_kernel
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference
from pam_interfaces.units import PA_PER_BAR
from pam_sim.kernels import MUSCLE_COEFFICIENTS

PAPER_K1 = (-8.869, 0.038, 1.126, -0.301, -22.327, 0.031, 1.048, 0.048)  # dual-PAM paper Eq. 32
PAPER_K2 = (0.117, -0.529, -0.375, 1.773, 0.076, -0.235, 0.005, 1.007)


@dataclass(frozen=True, kw_only=True)
class LqrConfig:
    """A `controllers.<name>` block with `law: lqr`."""

    law: str = param("lqr")
    target_rad: tuple[float, ...] = param("rad; [theta1*, theta2*], the operating point")
    q_diag: tuple[float, ...] = param("Q diagonal for [th1, th2, th1', th2'] (SI)", default=[1.0, 1.0, 0.1, 0.1])
    r_diag: tuple[float, ...] = param("R diagonal for [p1, p2] in bar^2 (scaled to Pa inside)", default=[1.0, 1.0])
    gains: str = param("designed (Riccati) or paper (Eq. 32)", default="designed", choices=("designed", "paper"))
    model: dict[str, Any] = param(
        "the design model: the arm's parameters as identified (the dual_pam_arm "
        "plant.params schema; the regulator lag is not used by the design)"
    )
    paper_reading: str = param(
        "with gains: paper, what Eq. 32's K e_q is: pressure_bar (p [bar] = p_ff - K e_q) "
        "or force (p = p_ff - K e_q / lambda, Eq. 29 as printed)",
        default="pressure_bar",
        choices=("pressure_bar", "force"),
    )

    def validate(self, prefix: str) -> None:
        if len(self.target_rad) != 2:
            raise ConfigError(f"{prefix}.target_rad", "needs [theta1, theta2]")
        if len(self.q_diag) != 4 or any(q < 0 for q in self.q_diag):
            raise ConfigError(f"{prefix}.q_diag", "needs 4 entries >= 0")
        if len(self.r_diag) != 2 or any(r <= 0 for r in self.r_diag):
            raise ConfigError(f"{prefix}.r_diag", "needs 2 entries > 0")


class LqrLaw:
    """Eq. 29 with a designed or the published gain."""

    def __init__(self, config: LqrConfig, model: Any, period_s: float) -> None:
        self.config = config
        self.model = model
        self.target = np.array([*config.target_rad, 0.0, 0.0])
        a, b, self.u_target = model.linearize(np.array(config.target_rad))
        self.a, self.b = a, b
        ad, bd = zero_order_hold(a, b, period_s)
        scale = np.diag([1.0 / PA_PER_BAR] * 2)  # R is given per bar^2; u is in Pa
        r = scale @ np.diag(config.r_diag) @ scale
        self.k = dlqr(ad, bd, np.diag(config.q_diag), r)
        self.closed_loop_poles = np.linalg.eigvals(ad - bd @ self.k)
        # the kernel's arrays (`lqr_kernel`), as lists: K, target, its pressures; the design geometry and muscles
        self._law = [float(v) for v in (*self.k.ravel(), *self.target, *self.u_target)]
        self._design = model._kernel_constants(period_s).tolist()
        self._muscles = [float(getattr(m, name)) for m in model.muscles for name in MUSCLE_COEFFICIENTS]
        if config.gains == "paper":
            self.paper_k = np.array([PAPER_K1, PAPER_K2])
            self.lambdas = np.array(
                [
                    law.f1 - law.s1 * length - law.s3 * length**2
                    for law, length in zip(model.muscles, model.lengths, strict=True)
                ]
            )  # Eq. 23
            # bar per unit of K e_q: Eq. 29 as printed divides a force by lambda; else K e_q is in bar
            self.bar_per_k_unit = 1.0 / self.lambdas if config.paper_reading == "force" else np.ones(2)
            self.paper_target = np.array(
                [
                    model.muscle_length(0, self.target[0]),
                    model.muscle_length(1, self.target[1]),
                    *self.target[:2],
                    0,
                    0,
                    0,
                    0,
                ]
            )

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """State feedback with a static feed-forward: nothing to initialise."""

    def feedforward(self, theta: np.ndarray) -> np.ndarray:
        """The pressures that hold the design model at rest at `theta`; the target's where the muscles cannot."""
        return np.array(
            lqr_kernel.feedforward(self._law, self._design, self._muscles, float(theta[0]), float(theta[1]))
        )

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        if self.config.gains == "paper":
            theta, omega = measurement.position[:2], measurement.velocity[:2]
            state = np.array([*measurement.position[2:4], *theta, *measurement.velocity[2:4], *omega])
            feedback = (self.paper_k @ (state - self.paper_target)) * self.bar_per_k_unit * PA_PER_BAR
            return self.feedforward(theta) - feedback
        (th1, th2), (w1, w2) = measurement.position[:2].tolist(), measurement.velocity[:2].tolist()
        return lqr_kernel.lqr_tick(self._law, self._design, self._muscles, th1, th2, w1, w2)


def closed_loop_poles(law: LqrLaw, step: float = 1e-6) -> np.ndarray:
    """Eigenvalues [1/s] of the arm + law linearised at the target, pressures applied at once.

    Continuous time, no sampling and no regulator lag (the paper's simulation): the Jacobian of
    [theta', theta''(theta, theta', p(theta, theta'))] by central differences, through the law's
    own `compute` (feed-forward of the measured angles included) and the nonlinear model.
    """
    model = law.model
    zero = Reference(np.zeros(4), np.zeros(4), np.zeros(4))

    def rate(x: np.ndarray) -> np.ndarray:
        position, velocity, effort = model.measured_outputs(np.array([*x, 0.0, 0.0]))
        pressures = law.compute(0.0, Measurement(position, velocity, effort, np.zeros(2)), zero)
        return np.r_[x[2:], model.acceleration(np.array([*x, *pressures]))]

    x0 = law.target
    jacobian = np.column_stack([(rate(x0 + step * e) - rate(x0 - step * e)) / (2.0 * step) for e in np.eye(4)])
    return np.linalg.eigvals(jacobian)


def printed_model_rank(params: Any, f2: float) -> int:
    """Controllability rank of dual-PAM paper Eq. 26-28 as printed (8 states), for a value of f2.

    A_q = [[0, I], [-M'^-1 G_q, -M'^-1 C'_f]], B_q = [[0], [M'^-1 B3]] with c1..c4 of Eq. 28,
    a5 of Eq. 10, b1, b4 of Eq. 23 at p0 = 0 and B3 = [[-f1, 0, 0, 0], [0, -f2, 0, 0]]^T.
    """
    m1, m2, l1, l2, g = (
        params.upper_mass_kg,
        params.lower_mass_kg,
        params.upper_length_m,
        params.lower_length_m,
        params.gravity_m_s2,
    )
    i1, i2, r = params.upper_inertia_kg_m2, params.lower_inertia_kg_m2, params.muscle_offset_m
    c1 = i1 + i2 + m2 * l1**2 + 0.25 * m2 * l2**2 + m2 * l1 * l2
    c2 = i2 + 0.25 * m2 * l2**2 + 0.5 * m2 * l1 * l2
    c3, c4 = -(0.5 * m1 + m2) * g * l1, -0.5 * m2 * g * l2
    a5 = 4.0 * i2 + m2 * l2**2
    m = np.array([[c1 / r**2, c2 / r**2, 0, 0], [c2 / r**2, a5 / (4 * r**2), 0, 0], [1 / r, 0, 1, 0], [0, 1 / r, 0, 1]])
    c = np.diag([params.muscle_upper.d0, params.muscle_lower.d0, 0.0, 0.0])  # b1, b4 at p0 = 0
    gq = np.zeros((4, 4))
    gq[0, 2:] = ((c3 + c4) / r, c4 / r)
    gq[1, 2:] = (c4 / r, c4 / r)
    b3 = np.array([[-params.muscle_upper.f1, 0.0], [0.0, -f2], [0.0, 0.0], [0.0, 0.0]])
    m_inv = np.linalg.inv(m)
    a = np.block([[np.zeros((4, 4)), np.eye(4)], [-m_inv @ gq, -m_inv @ c]])
    b = np.vstack([np.zeros((4, 2)), m_inv @ b3])
    return int(np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(a, k) @ b for k in range(8)])))


@control_law("lqr", "LQR with nonlinear feed-forward (dual-PAM paper)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> LqrLaw:
    """Entry point: the design model is the block's `model`, built at configure time only."""
    from pam_sim.models.dual_pam_arm import DualPamArmModel, DualPamParams

    config = load_section(LqrConfig, block, prefix)
    if len(rig.chambers) != 2:
        raise ConfigError(
            f"{prefix}.law",
            f"lqr drives the two muscles of the dual-PAM arm; rig '{rig.name}' has {len(rig.chambers)} chamber(s)",
        )
    # kernel="python": the design model is only linearised, never stepped (no numba import for it)
    model = DualPamArmModel(load_section(DualPamParams, config.model, f"{prefix}.model"), kernel="python")
    for name, muscle in (("muscle_upper", model.muscles[0]), ("muscle_lower", model.muscles[1])):
        if muscle.f1 <= 0.0:
            raise ConfigError(f"{prefix}.model.{name}.f1", "must be > 0")
    try:
        return LqrLaw(config, model, rig.timing.period_s)
    except ValueError as err:
        raise ConfigError(f"{prefix}.target_rad", str(err)) from None
