"""numba kernel of one `fuzzy_eso_blf` tick: planner (Eq. 8-9), fuzzy basis (Eq. 47), ESO (Eq. 11), Eq. 20-22.

`FuzzyEsoBlf.compute` written over float64 scalars and arrays, operation for operation (Python's
`max`/`min` spelled as the comparisons they make, so NaN takes the same branch). It is NOT bit
identical to the reference: numpy evaluates `exp` and `**` of arrays with its own SIMD routines,
which differ from libm's (used here) in the last bit for a few per cent of arguments; `@` is called
as the same BLAS `np.dot` and numpy's pairwise sum is copied, so those agree. The closed loop stays
within rounding of the reference: `test/pam_control/test_fuzzy_eso_kernel.py` bounds setpoints to
1e-12 bar (1e-7 Pa) over the rig's default run (measured over 30 s: 2e-9 Pa, 5e-13 N).

As in `pam_sim.kernels`, where Python's float `**` raises (past 1e308: OverflowError, e.g. a 1e200 Pa
reading) the kernel raises the same error at the same operation.

State vector (`FuzzyEsoBlfKernel.state`), in this order: `STATE`. A change to `FuzzyEsoBlf.compute`
(or to its Planner, DirectInverseHysteresis, fuzzy_basis, FuzzyEso) must be made here too:
`test/pam_control/test_fuzzy_eso_kernel.py` fails until both agree.
"""

from __future__ import annotations

import math

import numpy as np

from pam_control.compiled import RANGE_ERROR
from pam_interfaces.units import PA_PER_BAR

STATE = (
    "last_velocity",  # planner: previous piston velocity (valid if has_last_velocity)
    "has_last_velocity",
    "acceleration",  # planner: filtered chi''
    "p_d",  # planner: previous planned pressure (valid if has_p_d)
    "has_p_d",
    "p_d_rate",
    "p_d_accel",
    "play_last",  # inverse hysteresis: previous play input (valid if has_play_last)
    "has_play_last",
    "x1",  # ESO x1^, x2^, x_e^
    "x2",
    "xe",
    "u",  # valve input of the last tick
    "violations_z1",
    "violations_z2",
    "margin_z1",
    "margin_z2",
    "estimation_error_sq",
    "steps",
)
CONSTANTS = (
    "dt",
    "acceleration_filter_s",
    "moving_mass_kg",
    "rate_filter_s",
    "k_h",
    "k1",
    "k2",
    "mb1",
    "mb2",
    "mb1_sq",  # mb1**2 as Python computes it
    "mb2_sq",
    "zeta11",
    "zeta12",
    "zeta21",
    "zeta22",
    "lambda0",
    "lambda0_sq",
    "lambda0_cube",
    "sigma_theta",
    "varsigma_theta",
    "u_min",
    "u_max",
    "valve_a",
    "valve_b",
    "valve_c",
    "two",  # 2.0 as data: LLVM folds math.pow(x, 2.0) into x * x, not libm's pow(x, 2) (Python's x**2)
)


def work_layout(n_plays: int, n_poly: int, n_rules: int) -> dict[str, slice]:
    """Where each array of the law sits in the kernel's one `work` array (one argument, not six:
    each array argument costs numba's dispatcher ~0.2 us per call)."""
    sizes = {
        "plays": n_plays,
        "theta": n_rules,
        "thresholds": n_plays,
        "poly": n_poly,
        "weights": n_plays,
        "centres": n_rules,
    }
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


def fuzzy_eso_blf_tick(
    state: np.ndarray,
    constants: np.ndarray,
    work: np.ndarray,
    n_plays: int,
    n_poly: int,
    n_rules: int,
    pressure_pa: float,
    force_ref_n: float,
    piston_velocity: float,
) -> np.ndarray:
    """One tick of the law; updates `state` and the plays and theta in `work` in place; returns the
    setpoint [Pa] as a 1-element array (the law's output)."""
    plays = work[0:n_plays]  # the order of `work_layout`
    theta = work[n_plays : n_plays + n_rules]
    start = n_plays + n_rules
    thresholds = work[start : start + n_plays]
    poly = work[start + n_plays : start + n_plays + n_poly]
    weights = work[start + n_plays + n_poly : start + 2 * n_plays + n_poly]
    centres = work[start + 2 * n_plays + n_poly : start + 2 * n_plays + n_poly + n_rules]
    s, c = state, constants  # the constants by name, in `CONSTANTS` order
    dt, acceleration_filter, moving_mass, rate_filter, k_h = c[0], c[1], c[2], c[3], c[4]
    k1, k2, mb1, mb2, mb1_sq = c[5], c[6], c[7], c[8], c[9]
    mb2_sq, zeta11, zeta12, zeta21, zeta22 = c[10], c[11], c[12], c[13], c[14]
    lambda0, lambda0_sq, lambda0_cube, sigma_theta, varsigma_theta = c[15], c[16], c[17], c[18], c[19]
    u_min, u_max, valve_a, valve_b, valve_c = c[20], c[21], c[22], c[23], c[24]
    two = c[25]
    x1 = pressure_pa / PA_PER_BAR
    # Planner.step: Eq. 8 with the filtered acceleration, Eq. 9 by the inverse model
    if s[1] != 0.0:
        raw = (piston_velocity - s[0]) / dt
        s[2] += dt / (acceleration_filter + dt) * (raw - s[2])
    s[0], s[1] = piston_velocity, 1.0
    force = force_ref_n + moving_mass * s[2]
    force = force if (force >= 0.0 or math.isnan(force)) else 0.0  # np.maximum(force, 0.0): NaN passes
    f = k_h * force  # DirectInverseHysteresis: k_h * contact_force(F), contact_force(F >= 0) = F
    if s[8] == 0.0:
        for i in range(n_plays):
            v = f - thresholds[i]
            v = v if (v >= 0.0 or math.isnan(v)) else 0.0
            plays[i] = v if (v <= f or math.isnan(v)) else f
    elif f > s[7]:
        for i in range(n_plays):
            v = f - thresholds[i]
            plays[i] = v if (v >= plays[i] or math.isnan(v)) else plays[i]
    elif f < s[7]:
        for i in range(n_plays):
            plays[i] = f if (f <= plays[i] or math.isnan(f)) else plays[i]
    s[7], s[8] = f, 1.0
    powers = np.empty(poly.shape[0])
    for i in range(poly.shape[0]):
        powers[i] = math.pow(f, i + 1.0)
    inverse = np.dot(poly, powers) + np.dot(weights, plays)  # np.dot: the same BLAS ddot as numpy's `@`
    p_d = 0.0 if inverse < 0.0 else inverse  # max(inverse, 0.0)
    if s[4] != 0.0:
        alpha_f = dt / (rate_filter + dt)
        rate = s[5] + alpha_f * ((p_d - s[3]) / dt - s[5])
        s[6] += alpha_f * ((rate - s[5]) / dt - s[6])
        s[5] = rate
    s[3], s[4] = p_d, 1.0
    y_d, yd_rate, yd_accel = p_d, s[5], s[6]
    # fuzzy_basis(x1, x2^): Eq. 47 memberships
    phi = np.empty(n_rules)
    for i in range(n_rules):
        d1, d2 = x1 - centres[i], s[10] - centres[i]
        phi[i] = math.exp(-0.5 * (d1 * d1)) * math.exp(-0.5 * (d2 * d2))
    total = 0.0  # numpy's pairwise sum (`ndarray.sum`) for n <= 128, the same order of additions
    if n_rules < 8:
        for i in range(n_rules):
            total += phi[i]
    else:
        acc = phi[:8].copy()
        for i in range(8, n_rules - n_rules % 8, 8):
            for j in range(8):
                acc[j] += phi[i + j]
        total = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
        for i in range(n_rules - n_rules % 8, n_rules):
            total += phi[i]
    if total > 1e-300:
        for i in range(n_rules):
            phi[i] = phi[i] / total
    else:
        for i in range(n_rules):
            phi[i] = 1.0 / n_rules
    fuzzy = np.dot(theta, phi)
    # FuzzyEso.step: Eq. 11 by forward Euler
    l0 = lambda0
    e = x1 - s[9]
    d_x1 = s[10] + 3.0 * l0 * e
    d_x2 = valve_a * s[12] - valve_b * s[10] - valve_c * x1 + fuzzy + s[11] + 3.0 * l0 * l0 * e
    d_xe = lambda0_cube * e
    s[9] += dt * d_x1
    s[10] += dt * d_x2
    s[11] += dt * d_xe
    x2, xe, x1_hat = s[10], s[11], s[9]
    z1 = x1 - y_d
    margin = mb1 - abs(z1)
    s[15] = margin if margin < s[15] else s[15]  # min(margin, m)
    if abs(z1) >= mb1:
        s[13] += 1.0
    g1 = mb1_sq - z1 * z1
    if g1 <= 0.0:
        z1 = math.copysign(0.999 * mb1, z1)
        g1 = mb1_sq - z1 * z1
    zeta_sum = zeta11 + zeta12
    alpha = -k1 * z1 - 0.5 * zeta_sum * z1 / g1 + yd_rate  # Eq. 20
    g1_sq = math.pow(g1, two)
    if math.isinf(g1_sq) and not math.isinf(g1):  # Python's g1**2 raises
        raise OverflowError(RANGE_ERROR)
    dalpha_dx1 = -k1 - 0.5 * zeta_sum * (mb1_sq + z1 * z1) / g1_sq
    z2 = x2 - alpha
    margin = mb2 - abs(z2)
    s[16] = margin if margin < s[16] else s[16]
    if abs(z2) >= mb2:
        s[14] += 1.0
    g2 = mb2_sq - z2 * z2
    if g2 <= 0.0:
        z2 = math.copysign(0.999 * mb2, z2)
        g2 = mb2_sq - z2 * z2
    dalpha_sq = math.pow(dalpha_dx1, two)
    if math.isinf(dalpha_sq) and not math.isinf(dalpha_dx1):  # Python's dalpha_dx1**2 raises
        raise OverflowError(RANGE_ERROR)
    u = (
        -k2 * z2
        + valve_b * x2
        + valve_c * x1
        - fuzzy
        - xe
        - 3.0 * lambda0_sq * (x1 - x1_hat)
        + dalpha_dx1 * x2
        - dalpha_dx1 * yd_rate
        + yd_accel
        - g2 * z2 / (2.0 * zeta11)
        - 0.5 * zeta21 * dalpha_sq * z2 / g2
        - 0.5 * zeta22 * z2 / g2
    ) / valve_a  # Eq. 21
    gain, leak = sigma_theta * z2 / g2, sigma_theta * varsigma_theta
    for i in range(n_rules):  # Eq. 22
        theta[i] += dt * (gain * phi[i] - leak * theta[i])
    u = u_min if u_min > u else u  # max(u, u_min)
    u = u_max if u_max < u else u  # min(u, u_max)
    s[12] = u
    s[18] += 1.0
    error_sq = math.pow(x1 - x1_hat, two)
    if math.isinf(error_sq) and not math.isinf(x1 - x1_hat):  # Python's (x1 - x1_hat) ** 2 raises
        raise OverflowError(RANGE_ERROR)
    s[17] += error_sq
    out = np.empty(1)
    out[0] = u * valve_a / valve_c * PA_PER_BAR
    return out
