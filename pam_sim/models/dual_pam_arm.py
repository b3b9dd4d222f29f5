"""Two-link arm driven by two PAMs with parallel extension springs: dual-PAM paper (rig `dual_pam_arm`).

Re-derived with the Lagrangian in the joint angles (theta1 shoulder, theta2 elbow, relative),
because the paper's Eq. 9-25 (written in the muscle lengths) are partly garbled in the text.
The geometry is the paper's Eq. 1: Lx_i = sqrt(r^2 + L_i^2), alpha_i = asin(L_i / Lx_i),

    Lp_i = sqrt(r^2 + Lx_i^2 - 2 r Lx_i cos(alpha_i - theta_i))   (muscle i, spans joint i)
    Ls_i = sqrt(r^2 + Lx_i^2 - 2 r Lx_i cos(alpha_i + theta_i))   (spring i)

so Lp_i(0) = Ls_i(0) = L_i. With m_i = -dLp_i/dtheta_i (the muscle's moment arm):

    M(theta) theta'' + c(theta, theta') + G(theta) = Q_muscle - k_i (Ls_i - L_i) dLs_i/dtheta_i

M and G are those of the paper's T1, T2, P1, P2 (Eq. 3-7): link 1 with I1 about the
shoulder, link 2 with I2 about its centroid at L2/2. The muscle force is the paper's
three-element law (Eq. 22-23 expanded) in the contraction x_i = L_i - Lp_i:

    F_i = f0 + f1 p - (sp0 + sp1 p) x - (sp2 + sp3 p) x^2 - (dp0 + dp1 p) x'

with p the gauge pressure in bar (Eq. 31 coefficients per bar), clipped at F >= 0 and
damping >= 0 (Eq. 31's dp0 = -0.87 would give negative damping near 0 bar). Reading of
"p0, the nominal atmospheric pressure" of Eq. 23: p is gauge, p0 = 0 -- with p0 = 1 atm the
law would pull 143 N unpressurised. Values Eq. 31 leaves out: r = 0.05 m (it makes both
targets of the scenario satisfy Eq. 2 exactly), I1 = m1 L1^2 / 3, I2 = m2 L2^2 / 12
(slender rods). State vector: [theta1, theta2, theta1', theta2', p1 Pa, p2 Pa].

Long because: one model, whose geometry, dynamics, muscle law, compiled-kernel constants and
linearisation share its parameters and the state layout above.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import ConfigError, param
from pam_interfaces.units import PA_PER_BAR
from pam_sim import kernels
from pam_sim.models import plant_model
from pam_sim.models.common import FineSteps, model_params, regulator_lag


@dataclass(frozen=True, kw_only=True)
class MuscleLaw:
    """Dual-PAM paper Eq. 22-23 coefficients of one muscle (per bar, N, m, s)."""

    f0: float = param("N")
    f1: float = param("N/bar")
    s0: float = param("N/m; sp0 (muscle 1) or sp4 (muscle 2)")
    s1: float = param("N/(m bar); sp1 or sp5")
    s2: float = param("N/m^2; sp2 or sp6")
    s3: float = param("N/(m^2 bar); sp3 or sp7")
    d0: float = param("N s/m; dp0 or dp2")
    d1: float = param("N s/(m bar); dp1 or dp3")

    def force(self, p_bar: float, x: float, x_dot: float) -> float:
        damping = max(self.d0 + self.d1 * p_bar, 0.0)
        force = (
            self.f0
            + self.f1 * p_bar
            - (self.s0 + self.s1 * p_bar) * x
            - (self.s2 + self.s3 * p_bar) * x * x
            - damping * x_dot
        )
        return force if force > 0.0 else 0.0


@dataclass(frozen=True, kw_only=True)
class DualPamParams:
    """Physical parameters of the `dual_pam_arm` rig (plant.params); Eq. 31 unless marked."""

    upper_mass_kg: float = param("kg; m1", gt=0.0)
    lower_mass_kg: float = param("kg; m2", gt=0.0)
    upper_length_m: float = param("m; L1", gt=0.0)
    lower_length_m: float = param("m; L2", gt=0.0)
    upper_inertia_kg_m2: float = param("kg m^2; I1 about the shoulder (not in Eq. 31)", gt=0.0)
    lower_inertia_kg_m2: float = param("kg m^2; I2 about its centroid (not in Eq. 31)", gt=0.0)
    muscle_offset_m: float = param("m; r, muscle-to-bone distance (not in Eq. 31)", gt=0.0)
    spring_upper_n_per_m: float = param("N/m; k1", ge=0.0)
    spring_lower_n_per_m: float = param("N/m; k2", ge=0.0)
    gravity_m_s2: float = param("m/s^2; g", gt=0.0)
    joint_damping_n_m_s_per_rad: float = param("N m s/rad; bearing damping (not in the paper)", default=0.0, ge=0.0)
    muscle_upper: MuscleLaw = param("muscle 1 (shoulder)")
    muscle_lower: MuscleLaw = param("muscle 2 (elbow)")
    regulator_time_constant_s: float = param("s; first-order lag of each regulator", gt=0.0)


class DualPamArmModel:
    """The full nonlinear dual-PAM arm (not the linearisation)."""

    outputs = ("shoulder", "elbow", "muscle1_length", "muscle2_length")
    chambers = ("muscle1", "muscle2")

    def __init__(self, params: DualPamParams, kernel: str | None = None) -> None:
        """`kernel`: `python` or `numba` (`pam_control.compiled.kernel_path`; None: PAM_KERNEL)."""
        self.params = params
        r = params.muscle_offset_m
        self.lengths = (params.upper_length_m, params.lower_length_m)
        self.lx = tuple(math.hypot(r, length) for length in self.lengths)
        self.alpha = tuple(math.asin(length / lx) for length, lx in zip(self.lengths, self.lx, strict=True))
        self.muscles = (params.muscle_upper, params.muscle_lower)
        self.springs = (params.spring_upper_n_per_m, params.spring_lower_n_per_m)
        self._steps = FineSteps(kernels.arm_advance, kernel, self._kernel_constants)
        self.kernel = self._steps.path
        coefficients = [float(getattr(m, name)) for m in self.muscles for name in kernels.MUSCLE_COEFFICIENTS]
        self._muscle_coefficients = self._steps.data(coefficients)
        if self._steps.compiled:
            self.advance(self.initial_state(), np.zeros(len(self.chambers)), 1e-3, 0)  # kernels.WARM_UP

    # --- geometry (Eq. 1-2) -----------------------------------------------------------
    def muscle_length(self, i: int, theta: float) -> float:
        r, lx = self.params.muscle_offset_m, self.lx[i]
        return math.sqrt(r * r + lx * lx - 2.0 * r * lx * math.cos(self.alpha[i] - theta))

    def moment_arm(self, i: int, theta: float) -> float:
        """m_i = -dLp_i/dtheta_i: how much the muscle shortens per radian."""
        r, lx = self.params.muscle_offset_m, self.lx[i]
        return r * lx * math.sin(self.alpha[i] - theta) / self.muscle_length(i, theta)

    def spring_length(self, i: int, theta: float) -> float:
        r, lx = self.params.muscle_offset_m, self.lx[i]
        return math.sqrt(r * r + lx * lx - 2.0 * r * lx * math.cos(self.alpha[i] + theta))

    def angle_for_length(self, i: int, muscle_length_m: float) -> float:
        """Eq. 2: the joint angle at which muscle i has length Lp."""
        r, lx = self.params.muscle_offset_m, self.lx[i]
        cos_arg = (r * r + lx * lx - muscle_length_m**2) / (2.0 * r * lx)
        if not -1.0 <= cos_arg <= 1.0:
            raise ValueError(f"muscle {i + 1} length {muscle_length_m} m is out of the geometry's reach")
        return self.alpha[i] - math.acos(cos_arg)

    # --- dynamics -----------------------------------------------------------------------
    def mass_matrix(self, theta2: float) -> np.ndarray:
        p = self.params
        m2, l1, l2, i1, i2 = (
            p.lower_mass_kg,
            p.upper_length_m,
            p.lower_length_m,
            p.upper_inertia_kg_m2,
            p.lower_inertia_kg_m2,
        )
        c = math.cos(theta2)
        m11 = i1 + i2 + m2 * (l1 * l1 + 0.25 * l2 * l2 + l1 * l2 * c)
        m12 = i2 + m2 * (0.25 * l2 * l2 + 0.5 * l1 * l2 * c)
        m22 = i2 + 0.25 * m2 * l2 * l2
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, theta2: float, w1: float, w2: float) -> np.ndarray:
        h = 0.5 * self.params.lower_mass_kg * self.params.upper_length_m * self.params.lower_length_m * math.sin(theta2)
        return np.array([-h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1])

    def gravity(self, theta1: float, theta2: float) -> np.ndarray:
        p = self.params
        g2 = 0.5 * p.lower_mass_kg * p.gravity_m_s2 * p.lower_length_m * math.sin(theta1 + theta2)
        g1 = (0.5 * p.upper_mass_kg + p.lower_mass_kg) * p.gravity_m_s2 * p.upper_length_m * math.sin(theta1) + g2
        return np.array([g1, g2])

    def spring_torque(self, i: int, theta: float) -> float:
        r, lx = self.params.muscle_offset_m, self.lx[i]
        ls = self.spring_length(i, theta)
        return -self.springs[i] * (ls - self.lengths[i]) * r * lx * math.sin(theta + self.alpha[i]) / ls

    def muscle_torque(self, i: int, theta: float, omega: float, pressure_pa: float) -> float:
        arm = self.moment_arm(i, theta)
        x = self.lengths[i] - self.muscle_length(i, theta)
        return self.muscles[i].force(pressure_pa / PA_PER_BAR, x, arm * omega) * arm

    def generalized_forces(self, state: np.ndarray) -> np.ndarray:
        th1, th2, w1, w2, p1, p2 = (float(s) for s in state)
        q = np.array(
            [
                self.muscle_torque(0, th1, w1, p1) + self.spring_torque(0, th1),
                self.muscle_torque(1, th2, w2, p2) + self.spring_torque(1, th2),
            ]
        )
        q -= self.params.joint_damping_n_m_s_per_rad * np.array([w1, w2])
        return q - self.gravity(th1, th2) - self.coriolis(th2, w1, w2)

    def acceleration(self, state: np.ndarray) -> np.ndarray:
        """theta'' of the nonlinear model at `state` (pressures as in the state)."""
        (m11, m12), (_, m22) = self.mass_matrix(float(state[1]))
        q1, q2 = self.generalized_forces(state)
        det = m11 * m22 - m12 * m12  # > 0: M is positive definite (dual-PAM paper Eq. 18)
        return np.array([(m22 * q1 - m12 * q2) / det, (m11 * q2 - m12 * q1) / det])

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """Semi-implicit Euler: velocities first, then angles; exact regulator lags."""
        tau = self.params.regulator_time_constant_s
        new = np.array(state, dtype=float)
        new[4] = regulator_lag(new[4], float(command_pa[0]), dt, tau)
        new[5] = regulator_lag(new[5], float(command_pa[1]), dt, tau)
        new[2:4] = new[2:4] + dt * self.acceleration(new)
        new[0:2] = new[0:2] + dt * new[2:4]
        return new

    def advance(self, state: np.ndarray, command_pa: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """`steps` calls of `step`, by the kernel `pam_sim.kernels.arm_advance` (`FineSteps`)."""
        run = self._steps
        c1, c2 = float(command_pa[0]), float(command_pa[1])
        return run.run(run.data(state), run.constants(dt), self._muscle_coefficients, c1, c2, dt, steps)

    def _kernel_constants(self, dt: float) -> np.ndarray:
        """The constants of `kernels.arm_advance` for fine step `dt`, in `kernels.ARM_CONSTANTS` order."""
        p = self.params
        m1, m2, l1, l2, i1, i2, g = (
            p.upper_mass_kg,
            p.lower_mass_kg,
            p.upper_length_m,
            p.lower_length_m,
            p.upper_inertia_kg_m2,
            p.lower_inertia_kg_m2,
            p.gravity_m_s2,
        )
        r = p.muscle_offset_m
        (lx1, lx2), (a1, a2), (len1, len2), (k1, k2) = self.lx, self.alpha, self.lengths, self.springs
        named = {
            "damping": p.joint_damping_n_m_s_per_rad,
            "lag": 1.0 - math.exp(-dt / p.regulator_time_constant_s),
            "m2": m2,
            "i2": i2,
            "m11_base": i1 + i2,
            "m11_lengths": l1 * l1 + 0.25 * l2 * l2,
            "l1l2": l1 * l2,
            "m12_lengths": 0.25 * l2 * l2,
            "m12_cos": 0.5 * l1 * l2,
            "m22": i2 + 0.25 * m2 * l2 * l2,
            "gravity2": 0.5 * m2 * g * l2,
            "gravity1": (0.5 * m1 + m2) * g * l1,
            "coriolis": 0.5 * m2 * l1 * l2,
            "r": r,
            "lx1": lx1,
            "lx2": lx2,
            "a1": a1,
            "a2": a2,
            "rlx1": r * lx1,
            "rlx2": r * lx2,
            "sum1": r * r + lx1 * lx1,
            "sum2": r * r + lx2 * lx2,
            "two1": 2.0 * r * lx1,
            "two2": 2.0 * r * lx2,
            "len1": len1,
            "len2": len2,
            "k1": k1,
            "k2": k2,
        }
        return np.array([float(named[name]) for name in kernels.ARM_CONSTANTS])

    def initial_state(self) -> np.ndarray:
        return np.zeros(6)

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, velocity, effort, _ = self.measured_floats(state)
        return np.array(position), np.array(velocity), np.array(effort)

    def measured_floats(self, state: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
        """(position, velocity, effort, chamber pressures) as lists: the plant's per-tick read."""
        th1, th2, w1, w2, p1, p2 = state.tolist() if type(state) is np.ndarray else (float(s) for s in state)
        lengths = [self.muscle_length(0, th1), self.muscle_length(1, th2)]
        rates = [-self.moment_arm(0, th1) * w1, -self.moment_arm(1, th2) * w2]
        torques = [self.muscle_torque(0, th1, w1, p1), self.muscle_torque(1, th2, w2, p2)]
        forces = [t / self.moment_arm(i, a) for i, (t, a) in enumerate(zip(torques, (th1, th2), strict=True))]
        return [th1, th2, *lengths], [w1, w2, *rates], [*torques, *forces], [p1, p2]

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[4], state[5]])

    # --- equilibrium and linearisation (dual-PAM paper Eq. 26-28) ------------------------
    def equilibrium_pressures(self, theta: np.ndarray) -> np.ndarray:
        """Gauge pressures [Pa] that hold the arm at rest at `theta`."""
        th = [float(theta[0]), float(theta[1])]
        need = self.gravity(*th) - np.array([self.spring_torque(0, th[0]), self.spring_torque(1, th[1])])
        pressures = []
        for i in range(2):
            arm = self.moment_arm(i, th[i])
            x = self.lengths[i] - self.muscle_length(i, th[i])
            law = self.muscles[i]
            force = need[i] / arm
            if force < 0.0:
                raise ValueError(f"muscle {i + 1} would have to push to hold theta = {th}")
            pressures.append(
                (force - law.f0 + law.s0 * x + law.s2 * x * x) / (law.f1 - law.s1 * x - law.s3 * x * x) * PA_PER_BAR
            )
        return np.array(pressures)

    def linearize(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, u_op) of x' = A dx + B du about the rest point at `theta` (Eq. 26).

        State [theta1, theta2, theta1', theta2'], input the two gauge pressures [Pa]; the
        regulator lag is left out, as in the paper. Analytic partial derivatives: at a rest
        point the bracket M^-1 (...) vanishes, so dM/dtheta drops out.
        """
        th = [float(theta[0]), float(theta[1])]
        u_op = self.equilibrium_pressures(np.array(th))
        p = self.params
        r = p.muscle_offset_m
        dq_dth = np.zeros((2, 2))
        dq_dw = np.zeros((2, 2))
        dq_dp = np.zeros((2, 2))
        for i in range(2):
            law, lx, a = self.muscles[i], self.lx[i], self.alpha[i]
            pb = u_op[i] / PA_PER_BAR
            lp = self.muscle_length(i, th[i])
            arm = self.moment_arm(i, th[i])
            x = self.lengths[i] - lp
            force = law.force(pb, x, 0.0)
            d_arm = (-r * lx * math.cos(a - th[i]) + arm * arm) / lp
            df_dx = -(law.s0 + law.s1 * pb) - 2.0 * (law.s2 + law.s3 * pb) * x
            ls = self.spring_length(i, th[i])
            n = r * lx * math.sin(th[i] + a) / ls
            dn = (r * lx * math.cos(th[i] + a) - n * n) / ls
            spring = -self.springs[i] * (n * n + (ls - self.lengths[i]) * dn)
            dq_dth[i, i] = df_dx * arm * arm + force * d_arm + spring
            dq_dw[i, i] = -max(law.d0 + law.d1 * pb, 0.0) * arm * arm - p.joint_damping_n_m_s_per_rad
            dq_dp[i, i] = (law.f1 - law.s1 * x - law.s3 * x * x) * arm / PA_PER_BAR
        c12 = 0.5 * p.lower_mass_kg * p.gravity_m_s2 * p.lower_length_m * math.cos(th[0] + th[1])
        c1 = (0.5 * p.upper_mass_kg + p.lower_mass_kg) * p.gravity_m_s2 * p.upper_length_m * math.cos(th[0])
        dg = np.array([[c1 + c12, c12], [c12, c12]])
        m_inv = np.linalg.inv(self.mass_matrix(th[1]))
        a_mat = np.zeros((4, 4))
        a_mat[0:2, 2:4] = np.eye(2)
        a_mat[2:4, 0:2] = m_inv @ (dq_dth - dg)
        a_mat[2:4, 2:4] = m_inv @ dq_dw
        b_mat = np.zeros((4, 2))
        b_mat[2:4, :] = m_inv @ dq_dp
        return a_mat, b_mat, u_op


@plant_model("dual_pam_arm")
def build(plant_section: Mapping[str, Any]) -> DualPamArmModel:
    """Entry point: the `dual_pam_arm` model."""
    model = DualPamArmModel(model_params(DualPamParams, plant_section))
    for i, muscle in enumerate(model.muscles):
        if muscle.f1 <= 0.0:
            raise ConfigError(f"plant.params.muscle_{('upper', 'lower')[i]}.f1", "must be > 0")
    return model
