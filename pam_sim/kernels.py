"""numba kernels of the plant models' fine-step loops (`pam_control.compiled` chooses the path).

Each kernel is its model's `advance`: `step`'s fine steps over float64 scalars with the constant
sub-expressions taken out of the loop, the same IEEE operations in the same order (comparisons
spelled as Python's `max`/`min` evaluate them, so NaN takes the same branch). The model builds the
constants once and calls the kernel: compiled on the numba path, as plain Python on Python floats
otherwise, the same bits (`test/pam_sim/test_kernels.py`, `test/pam_sim/test_model_advance.py`).

Python's `math` and float `**` raise where IEEE arithmetic gives inf or NaN: `math.cos(inf)`
(ValueError, the arm at an infinite angle), `x ** 2` past 1e308 (OverflowError, the horizontal rig
at |v| > 1e154 m/s). Compiled, they do not: each kernel checks for those arguments and raises the
same error with the same message (`DOMAIN_ERROR`, `RANGE_ERROR`), so a run that blows up is an error
row on both paths.

WARM_UP: numba loads a kernel's machine code from its cache (or compiles it) at the first call of a
signature, 30-100 ms per kernel. A model (and the fuzzy_eso_blf law) built on the numba path
therefore calls its kernel once when built, with 0 fine steps (on copies for the law): in realtime
that first call fell on the first ticks (cylinder, 1 kHz, SCHED_FIFO, idle: latency p99 120-138 ms
and 935-948 Hz achieved, against 1.4-21 ms and 983-994 Hz with PAM_KERNEL=python).

Keeping them equal: a change to a model's `step` must be made in its kernel too (and in the
model's `_kernel_constants`); test_advance_equals_the_step_loop fails until both agree.
"""

from __future__ import annotations

import math

import numpy as np

from pam_control.compiled import DOMAIN_ERROR, RANGE_ERROR
from pam_interfaces.units import PA_PER_BAR

# cylinder_force: order of the constants array built by CylinderForceModel
CYLINDER_CONSTANTS = (
    "disturbed",  # 1.0 if disturbance_amplitude != 0
    "amplitude",
    "start",
    "omega",  # 2 pi f_d
    "a",
    "c",
    "offset",
    "presliding",
    "area",
    "mass",
    "weight",  # M g cos(theta)
    "seal",
    "seal_per_pa",
    "retraction",
    "contact_k",
    "contact_c",
    "end_stop",
    "end_stop_k",
    "end_stop_damping",
)


def cylinder_advance(
    state: np.ndarray, constants: np.ndarray, u_command: float, dt: float, valve_denominator: float, steps: int
) -> np.ndarray:
    """`CylinderForceModel.advance` over `steps` fine steps (fuzzy-ESO paper Eq. 1-3 valve, Eq. 2 load)."""
    t, pressure, rate, chi, chi_dot, zeta = state[0], state[1], state[2], state[3], state[4], state[5]
    disturbed = constants[0] != 0.0
    amplitude, start, omega = constants[1], constants[2], constants[3]
    a, c, offset = constants[4], constants[5], constants[6]
    presliding, area, mass, weight = constants[7], constants[8], constants[9], constants[10]
    seal, seal_per_pa, retraction = constants[11], constants[12], constants[13]
    contact_k, contact_c = constants[14], constants[15]
    end_stop, end_stop_k, end_stop_damping = constants[16], constants[17], constants[18]
    for _ in range(steps):
        if disturbed and not t < start and math.isinf(omega * t):
            raise ValueError(DOMAIN_ERROR)
        u = u_command + (amplitude * math.sin(omega * t) if disturbed and not t < start else 0.0)
        p_bar, rate_bar = pressure / PA_PER_BAR, rate / PA_PER_BAR
        rate_bar = (rate_bar + dt * (a * u - c * p_bar - offset)) / valve_denominator
        p_bar += dt * rate_bar
        if p_bar < 0.0:
            p_bar = 0.0
            rate_bar = 0.0 if rate_bar < 0.0 else rate_bar  # max(rate_bar, 0.0)
        pressure, rate = p_bar * PA_PER_BAR, rate_bar * PA_PER_BAR
        zeta = (zeta + dt * chi_dot / presliding) / (1.0 + dt * abs(chi_dot) / presliding)
        friction = seal + seal_per_pa * (0.0 if pressure < 0.0 else pressure)  # max(pressure, 0.0)
        if not zeta >= 0.0:
            friction = friction * retraction
        force = area * pressure - weight - friction * zeta
        damping = 0.0
        if chi > 0.0:
            force -= contact_k * chi
            damping = contact_c
        if chi < end_stop:
            force += end_stop_k * (end_stop - chi)
            damping += end_stop_damping
        chi_dot = (chi_dot + dt * force / mass) / (1.0 + dt * damping / mass)
        chi += dt * chi_dot
        t = t + dt
    out = np.empty(6)
    out[0], out[1], out[2], out[3], out[4], out[5] = t, pressure, rate, chi, chi_dot, zeta
    return out


# single_pam_horizontal: order of the constants array built by HorizontalPamModel
HORIZONTAL_CONSTANTS = (
    "lag",  # 1 - exp(-dt / tau), regulator_lag's factor
    "sigma0",
    "sigma1",
    "dt_sigma0",
    "coulomb",
    "stribeck",
    "static_excess",  # F_s - F_c
    "b0",
    "b1",
    "sigma2",
    "f1",
    "load",
    "k0",
    "k1",
    "mass",
    "two",  # 2.0 as data: LLVM folds x ** 2.0 into x * x, not libm's pow(x, 2) (Python's x**2)
)


def horizontal_advance(state: np.ndarray, constants: np.ndarray, command: float, dt: float, steps: int) -> np.ndarray:
    """`HorizontalPamModel.advance` over `steps` fine steps (ZN paper Eq. 1 with LuGre table friction)."""
    x, v, z, pressure = state[0], state[1], state[2], state[3]
    lag, sigma0, sigma1, dt_sigma0 = constants[0], constants[1], constants[2], constants[3]
    coulomb, stribeck, static_excess = constants[4], constants[5], constants[6]
    b0, b1, sigma2, f1, load = constants[7], constants[8], constants[9], constants[10], constants[11]
    k0, k1, mass, two = constants[12], constants[13], constants[14], constants[15]
    for _ in range(steps):
        pressure = pressure + (command - pressure) * lag
        v_ratio = v / stribeck
        v_ratio_sq = v_ratio**two  # as Python: libm pow, OverflowError(RANGE_ERROR) past 1e308
        if math.isinf(v_ratio_sq) and not math.isinf(v_ratio):
            raise OverflowError(RANGE_ERROR)
        g = coulomb + static_excess * math.exp(-v_ratio_sq)  # friction_limit
        z_new = (z + dt * v) / (1.0 + dt_sigma0 * abs(v) / g) if g > 0.0 else 0.0
        z_dot = (z_new - z) / dt
        friction = sigma0 * z_new + sigma1 * z_dot
        damping = b0 + b1 * pressure + sigma2
        force = f1 * pressure - load - (k0 + k1 * pressure) * x - friction
        v = (v + dt * force / mass) / (1.0 + dt * damping / mass)
        x += dt * v
        z = z_new
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = x, v, z, pressure
    return out


# dual_pam_arm: order of the constants array built by DualPamArmModel
ARM_CONSTANTS = (
    "damping",
    "lag",
    "m2",
    "i2",
    "m11_base",
    "m11_lengths",
    "l1l2",
    "m12_lengths",
    "m12_cos",
    "m22",
    "gravity2",
    "gravity1",
    "coriolis",
    "r",
    "lx1",
    "lx2",
    "a1",
    "a2",
    "rlx1",
    "rlx2",
    "sum1",
    "sum2",
    "two1",
    "two2",
    "len1",
    "len2",
    "k1",
    "k2",
)
MUSCLE_COEFFICIENTS = ("f0", "f1", "s0", "s1", "s2", "s3", "d0", "d1")  # each muscle's, muscle 1 then 2


def arm_advance(
    state: np.ndarray, constants: np.ndarray, muscles: np.ndarray, c1: float, c2: float, dt: float, steps: int
) -> np.ndarray:
    """`DualPamArmModel.advance` over `steps` fine steps (the re-derived dual-PAM arm dynamics)."""
    k = constants
    damping, lag, m2, i2, m11_base, m11_lengths, l1l2 = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    m12_lengths, m12_cos, m22, gravity2, gravity1, coriolis = k[7], k[8], k[9], k[10], k[11], k[12]
    r, lx1, lx2, a1, a2, rlx1, rlx2 = k[13], k[14], k[15], k[16], k[17], k[18], k[19]
    sum1, sum2, two1, two2, len1, len2, k1, k2 = k[20], k[21], k[22], k[23], k[24], k[25], k[26], k[27]
    th1, th2, w1, w2, p1, p2 = state[0], state[1], state[2], state[3], state[4], state[5]
    u = muscles
    for _ in range(steps):
        p1 = p1 + (c1 - p1) * lag
        p2 = p2 + (c2 - p2) * lag
        if math.isinf(th1) or math.isinf(th2) or math.isinf(th1 + th2):  # cos / sin of them below
            raise ValueError(DOMAIN_ERROR)
        c = math.cos(th2)  # mass_matrix
        m11 = m11_base + m2 * (m11_lengths + l1l2 * c)
        m12 = i2 + m2 * (m12_lengths + m12_cos * c)
        lp = math.sqrt(sum1 - two1 * math.cos(a1 - th1))  # joint 1
        arm = rlx1 * math.sin(a1 - th1) / lp
        # dual_pam_arm.MuscleLaw.force, inlined (a kernel calls no Python function); muscles[0:8]
        p_bar, x, x_dot = p1 / PA_PER_BAR, len1 - lp, arm * w1
        f0, f1, s0, s1, s2, s3, d0, d1 = u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7]
        muscle_damping = d0 + d1 * p_bar
        muscle_damping = 0.0 if muscle_damping < 0.0 else muscle_damping  # max(damping, 0.0)
        force = f0 + f1 * p_bar - (s0 + s1 * p_bar) * x - (s2 + s3 * p_bar) * x * x - muscle_damping * x_dot
        q1 = (force if force > 0.0 else 0.0) * arm
        ls = math.sqrt(sum1 - two1 * math.cos(a1 + th1))
        q1 += -k1 * (ls - len1) * r * lx1 * math.sin(th1 + a1) / ls
        lp = math.sqrt(sum2 - two2 * math.cos(a2 - th2))  # joint 2
        arm = rlx2 * math.sin(a2 - th2) / lp
        p_bar, x, x_dot = p2 / PA_PER_BAR, len2 - lp, arm * w2  # muscle 2: muscles[8:16]
        f0, f1, s0, s1, s2, s3, d0, d1 = u[8], u[9], u[10], u[11], u[12], u[13], u[14], u[15]
        muscle_damping = d0 + d1 * p_bar
        muscle_damping = 0.0 if muscle_damping < 0.0 else muscle_damping
        force = f0 + f1 * p_bar - (s0 + s1 * p_bar) * x - (s2 + s3 * p_bar) * x * x - muscle_damping * x_dot
        q2 = (force if force > 0.0 else 0.0) * arm
        ls = math.sqrt(sum2 - two2 * math.cos(a2 + th2))
        q2 += -k2 * (ls - len2) * r * lx2 * math.sin(th2 + a2) / ls
        q1, q2 = q1 - damping * w1, q2 - damping * w2
        gr2 = gravity2 * math.sin(th1 + th2)
        gr1 = gravity1 * math.sin(th1) + gr2
        h = coriolis * math.sin(th2)
        q1 = q1 - gr1 - -h * (2.0 * w1 * w2 + w2 * w2)
        q2 = q2 - gr2 - h * w1 * w1
        det = m11 * m22 - m12 * m12
        w1 = w1 + dt * ((m22 * q1 - m12 * q2) / det)
        w2 = w2 + dt * ((m11 * q2 - m12 * q1) / det)
        th1, th2 = th1 + dt * w1, th2 + dt * w2
    out = np.empty(6)
    out[0], out[1], out[2], out[3], out[4], out[5] = th1, th2, w1, w2, p1, p2
    return out


# The models' `measured_floats` for the compiled in-process loop (`pam_loop.fastloop`): the true
# positions, velocities and chamber pressures written into the given rows (the loop does not use the
# efforts: no law reads them and RunResult does not keep them). Same operations as the models', so
# the same bits (`test/pam_sim/test_kernels.py`); a change to a model's `measured_floats` must be
# made here too.


def horizontal_measure(
    state: np.ndarray, constants: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray
) -> None:
    """`HorizontalPamModel.measured_floats`: [x], [x'], [P]."""
    position[0], velocity[0], pressure[0] = state[0], state[1], state[3]


def cylinder_measure(
    state: np.ndarray, constants: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray
) -> None:
    """`CylinderForceModel.measured_floats`: [contact force, chi], [force rate, chi'], [p]."""
    chi, chi_dot = state[3], state[4]
    contact_k, contact_c = constants[14], constants[15]
    force = 0.0  # contact_force(chi, chi_dot)
    if not chi <= 0.0:
        force = contact_k * chi + contact_c * chi_dot
        force = 0.0 if force < 0.0 else force  # max(.., 0.0): 0.0 > force
    position[0], position[1] = force, chi
    velocity[0], velocity[1] = (contact_k * chi_dot if chi > 0.0 else 0.0), chi_dot
    pressure[0] = state[1]


def arm_measure(
    state: np.ndarray, constants: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray
) -> None:
    """`DualPamArmModel.measured_floats`: [th1, th2, Lp1, Lp2], [w1, w2, -m1 w1, -m2 w2], [p1, p2].

    Where Python raises (cos / sin of an infinite angle, a zero moment arm in its effort) this raises
    too: the compiled loop then leaves the run to the Python loop, whose error it is."""
    th1, th2, w1, w2 = state[0], state[1], state[2], state[3]
    a1, a2 = constants[16], constants[17]
    rlx1, rlx2, sum1, sum2, two1, two2 = (
        constants[18],
        constants[19],
        constants[20],
        constants[21],
        constants[22],
        constants[23],
    )
    if math.isinf(th1) or math.isinf(th2):
        raise ValueError(DOMAIN_ERROR)
    square1, square2 = sum1 - two1 * math.cos(a1 - th1), sum2 - two2 * math.cos(a2 - th2)
    if square1 < 0.0 or square2 < 0.0:
        raise ValueError(DOMAIN_ERROR)
    lp1, lp2 = math.sqrt(square1), math.sqrt(square2)  # muscle_length
    sin1, sin2 = math.sin(a1 - th1), math.sin(a2 - th2)
    if lp1 == 0.0 or lp2 == 0.0 or sin1 == 0.0 or sin2 == 0.0:  # Python: float division by zero
        raise ZeroDivisionError("float division by zero")
    arm1, arm2 = rlx1 * sin1 / lp1, rlx2 * sin2 / lp2  # moment_arm
    position[0], position[1], position[2], position[3] = th1, th2, lp1, lp2
    velocity[0], velocity[1], velocity[2], velocity[3] = w1, w2, -arm1 * w1, -arm2 * w2
    pressure[0], pressure[1] = state[4], state[5]
