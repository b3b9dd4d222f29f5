"""The `fuzzy_eso_blf` law's equations over flat arrays: planner (Eq. 8-9), fuzzy basis (Eq. 47), ESO
(Eq. 11), control (Eq. 20-22). One source for the law object and the compiled loop.

`pam_control.laws.fuzzy_eso.FuzzyEsoBlf` keeps its state in these arrays (lists) and runs these
functions as plain Python; `FuzzyEsoBlfKernel` and the compiled in-process loop (`pam_loop.fastloop`)
run them compiled by numba on float64 arrays. Python's `max`/`min` are spelled as the comparisons they
make (NaN takes the same branch); `exp` and `pow` are libm's on both (`math.exp`, `**`; numpy's SIMD
routines differ in the last bit); the dot products are numpy's BLAS `np.dot` on both and the sum of
the fuzzy strengths is numpy's pairwise order. So both give the same bits
(`test/pam_control/test_fuzzy_eso_kernel.py`). Where Python's float `**` raises (past 1e308:
OverflowError, e.g. a 1e200 Pa reading) the compiled form raises the same error at the same operation.

The arrays: `state` in `STATE` order, `constants` in `CONSTANTS` order, and `work`: the law's arrays
one after the other (`work_layout`: one argument, not eight: each array argument costs numba's
dispatcher ~0.2 us per call), the last two scratch space of a tick.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pam_control.compiled import RANGE_ERROR, kernel_step
from pam_interfaces.units import PA_PER_BAR

Floats = Any  # a list of Python floats (the law object) or a float64 array (compiled)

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
    "two",  # 2.0 as data: LLVM folds x ** 2.0 into x * x, not libm's pow(x, 2) (Python's x ** 2)
)
# the state's and constants' indices (numba reads these globals as compile-time constants)
_LAST_VELOCITY, _HAS_LAST_VELOCITY, _ACCELERATION, _P_D, _HAS_P_D, _P_D_RATE, _P_D_ACCEL = range(7)
_PLAY_LAST, _HAS_PLAY_LAST, _X1, _X2, _XE, _U = 7, 8, 9, 10, 11, 12
_VIOLATIONS_Z1, _VIOLATIONS_Z2, _MARGIN_Z1, _MARGIN_Z2, _ERROR_SQ, _STEPS = 13, 14, 15, 16, 17, 18
_DT, _ACCELERATION_FILTER, _MOVING_MASS, _RATE_FILTER, _K_H, _K1, _K2, _MB1, _MB2, _MB1_SQ = range(10)
_MB2_SQ, _ZETA11, _ZETA12, _ZETA21, _ZETA22, _LAMBDA0, _LAMBDA0_SQ, _LAMBDA0_CUBE = range(10, 18)
_SIGMA_THETA, _VARSIGMA_THETA, _U_MIN, _U_MAX, _VALVE_A, _VALVE_B, _VALVE_C, _TWO = range(18, 26)
WORK = ("plays", "theta", "thresholds", "poly", "weights", "centres", "powers", "phi")


def work_layout(n_plays: int, n_poly: int, n_rules: int) -> dict[str, slice]:
    """Where each array of the law sits in the kernel's one `work` array (`WORK` order; `offsets`)."""
    sizes = (n_plays, n_rules, n_plays, n_poly, n_plays, n_rules, n_poly, n_rules)
    layout, start = {}, 0
    for name, size in zip(WORK, sizes, strict=True):
        layout[name] = slice(start, start + size)
        start += size
    return layout


@kernel_step
def offsets(n_plays: int, n_poly: int, n_rules: int) -> tuple[int, int, int, int, int, int, int, int]:
    """The start of each `WORK` array in `work`, as `work_layout` places them."""
    theta = n_plays
    thresholds = theta + n_rules
    poly = thresholds + n_plays
    weights = poly + n_poly
    centres = weights + n_plays
    powers = centres + n_rules
    return 0, theta, thresholds, poly, weights, centres, powers, powers + n_poly


# The steps take the constants as a tuple and scalars where they can: each array handed to an inlined
# step costs the compiled loop a reference count taken and dropped (atomic operations; with the
# constants and the state handed as arrays the tick is 1.2x slower).


@kernel_step
def squared(x: float, two: float) -> float:
    """x ** 2 as Python's float `**` computes it (libm pow); past 1e308 it raises OverflowError as Python
    does (compiled code would give inf)."""
    square = x**two
    if math.isinf(square) and not math.isinf(x):
        raise OverflowError(RANGE_ERROR)
    return square


@kernel_step
def filtered_acceleration(
    has_last: float, last_velocity: float, acceleration: float, piston_velocity: float, dt: float, filter_s: float
) -> float:
    """chi'' of Eq. 8: the piston velocity's difference, through a first-order filter of `filter_s`."""
    if has_last == 0.0:
        return acceleration
    raw = (piston_velocity - last_velocity) / dt
    return acceleration + dt / (filter_s + dt) * (raw - acceleration)


@kernel_step
def play(state: float, f: float, r: float, has_last: float, last: float) -> float:
    """Eq. 10, one play operator S of threshold r: max(f - r, S) while f rises above the last input
    `last`, min(f, S) while it falls, S while it stays (a first input: min(max(f - r, 0), f)); numpy's
    maximum / minimum, so NaN passes."""
    if has_last == 0.0:
        v = f - r
        v = v if (v >= 0.0 or math.isnan(v)) else 0.0
        return v if (v <= f or math.isnan(v)) else f
    if f > last:
        v = f - r
        return v if (v >= state or math.isnan(v)) else state
    if f < last:
        return f if (f <= state or math.isnan(f)) else state
    return state


@kernel_step
def planned_pressure(
    state: Floats,
    k: Floats,
    work: Floats,
    n_plays: int,
    n_poly: int,
    n_rules: int,
    force_ref_n: float,
    piston_velocity: float,
) -> tuple[float, float, float]:
    """The planner (Eq. 8-9): (p_d [bar], p_d', p_d'') for the force reference F_nd. F_d = F_nd + M chi''
    clipped at 0 (the inverse model knows contact forces only); Eq. 9: p_d = sum c_i f^i + sum w_i S_i
    with f = k_h F_d, at least 0; filtered derivatives of p_d. `k`: the constants (a tuple, or any
    sequence in `CONSTANTS` order)."""
    plays, _, thresholds, poly, weights, _, powers, _ = offsets(n_plays, n_poly, n_rules)
    dt = k[_DT]
    acceleration = filtered_acceleration(
        state[_HAS_LAST_VELOCITY],
        state[_LAST_VELOCITY],
        state[_ACCELERATION],
        piston_velocity,
        dt,
        k[_ACCELERATION_FILTER],
    )
    state[_ACCELERATION] = acceleration
    state[_LAST_VELOCITY], state[_HAS_LAST_VELOCITY] = piston_velocity, 1.0
    force = force_ref_n + k[_MOVING_MASS] * acceleration
    force = force if (force >= 0.0 or math.isnan(force)) else 0.0  # contact_force: np.maximum(F, 0), NaN passes
    f = k[_K_H] * force
    has_last, last = state[_HAS_PLAY_LAST], state[_PLAY_LAST]
    for i in range(n_plays):
        work[plays + i] = play(work[plays + i], f, work[thresholds + i], has_last, last)
    state[_PLAY_LAST], state[_HAS_PLAY_LAST] = f, 1.0
    for i in range(n_poly):
        work[powers + i] = f ** (i + 1.0)
    inverse = float(np.dot(work[poly : poly + n_poly], work[powers : powers + n_poly]))
    inverse += float(np.dot(work[weights : weights + n_plays], work[plays : plays + n_plays]))
    p_d = 0.0 if inverse < 0.0 else inverse  # max(inverse, 0.0)
    if state[_HAS_P_D] != 0.0:
        alpha = dt / (k[_RATE_FILTER] + dt)
        rate = state[_P_D_RATE] + alpha * ((p_d - state[_P_D]) / dt - state[_P_D_RATE])
        state[_P_D_ACCEL] += alpha * ((rate - state[_P_D_RATE]) / dt - state[_P_D_ACCEL])
        state[_P_D_RATE] = rate
    state[_P_D], state[_HAS_P_D] = p_d, 1.0
    return p_d, state[_P_D_RATE], state[_P_D_ACCEL]


@kernel_step
def pairwise_sum(work: Floats, start: int, n: int) -> float:
    """The sum of work[start:start + n] in numpy's pairwise order (`ndarray.sum`, n <= 128)."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += work[start + i]
        return total
    acc = work[start : start + 8].copy()
    for i in range(8, n - n % 8, 8):
        for j in range(8):
            acc[j] += work[start + i + j]
    total = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
    for i in range(n - n % 8, n):
        total += work[start + i]
    return total


@kernel_step
def fuzzy_basis_into(work: Floats, centres: int, phi: int, n_rules: int, x1: float, x2: float) -> None:
    """phi(x1, x2) of Lemma 1 with the Eq. 47 memberships exp(-(x - c_i)^2 / 2), one rule per centre
    pair, normalised (uniform where every rule is below 1e-300), into work[phi:phi + n_rules]."""
    for i in range(n_rules):
        d1, d2 = x1 - work[centres + i], x2 - work[centres + i]
        work[phi + i] = math.exp(-0.5 * (d1 * d1)) * math.exp(-0.5 * (d2 * d2))
    total = pairwise_sum(work, phi, n_rules)
    for i in range(n_rules):
        work[phi + i] = work[phi + i] / total if total > 1e-300 else 1.0 / n_rules


@kernel_step
def observer_step(
    x1_hat: float, x2_hat: float, xe_hat: float, x1: float, u: float, fuzzy: float, k: Floats
) -> tuple[float, float, float]:
    """Eq. 11 by one forward-Euler step of dt: the fuzzy ESO's (x1^, x2^, x_e^) after the pressure x1
    [bar] under valve input u, with the fuzzy term th^' phi."""
    l0, dt = k[_LAMBDA0], k[_DT]
    e = x1 - x1_hat
    d_x1 = x2_hat + 3.0 * l0 * e
    d_x2 = k[_VALVE_A] * u - k[_VALVE_B] * x2_hat - k[_VALVE_C] * x1 + fuzzy + xe_hat + 3.0 * l0 * l0 * e
    d_xe = k[_LAMBDA0_CUBE] * e
    return x1_hat + dt * d_x1, x2_hat + dt * d_x2, xe_hat + dt * d_xe


@kernel_step
def inside_barrier(z: float, bound: float, bound_sq: float) -> tuple[float, float]:
    """(z, bound^2 - z^2) with z pulled to 0.999 of the barrier where it is outside (the BLF's log is
    defined inside only)."""
    g = bound_sq - z * z
    if g <= 0.0:
        z = math.copysign(0.999 * bound, z)
        g = bound_sq - z * z
    return z, g


@kernel_step
def virtual_control(k: Floats, z1: float, yd_rate: float) -> tuple[float, float]:
    """Eq. 20: (alpha, d alpha / d x1) for z1 = x1 - y_d."""
    k1, mb1_sq = k[_K1], k[_MB1_SQ]
    z1, g1 = inside_barrier(z1, k[_MB1], mb1_sq)
    zeta_sum = k[_ZETA11] + k[_ZETA12]
    alpha = -k1 * z1 - 0.5 * zeta_sum * z1 / g1 + yd_rate
    dalpha_dx1 = -k1 - 0.5 * zeta_sum * (mb1_sq + z1 * z1) / squared(g1, k[_TWO])
    return alpha, dalpha_dx1


@kernel_step
def control_input(
    k: Floats,
    x1: float,
    x2: float,
    xe: float,
    x1_hat: float,
    fuzzy: float,
    z2: float,
    dalpha_dx1: float,
    yd_rate: float,
    yd_accel: float,
) -> tuple[float, float, float]:
    """Eq. 21 (the standard BLF backstepping law with the Young-inequality terms of Eq. 33-34) on the
    observer's state (x1^, x2^, x_e^) for z2 = x2^ - alpha: (u before its clamp, z2, mb2^2 - z2^2)."""
    z2, g2 = inside_barrier(z2, k[_MB2], k[_MB2_SQ])
    dalpha_sq = squared(dalpha_dx1, k[_TWO])
    u = (
        -k[_K2] * z2
        + k[_VALVE_B] * x2
        + k[_VALVE_C] * x1
        - fuzzy
        - xe
        - 3.0 * k[_LAMBDA0_SQ] * (x1 - x1_hat)
        + dalpha_dx1 * x2
        - dalpha_dx1 * yd_rate
        + yd_accel
        - g2 * z2 / (2.0 * k[_ZETA11])
        - 0.5 * k[_ZETA21] * dalpha_sq * z2 / g2
        - 0.5 * k[_ZETA22] * z2 / g2
    ) / k[_VALVE_A]
    return u, z2, g2


@kernel_step
def adapt(work: Floats, theta: int, phi: int, n_rules: int, k: Floats, z2: float, g2: float) -> None:
    """Eq. 22 by one Euler step: th^' = s_th (z2 / (mb2^2 - z2^2)) phi - s_th c_th th^, g2 = mb2^2 - z2^2."""
    sigma, dt = k[_SIGMA_THETA], k[_DT]
    gain, leak = sigma * z2 / g2, sigma * k[_VARSIGMA_THETA]
    for i in range(n_rules):
        work[theta + i] += dt * (gain * work[phi + i] - leak * work[theta + i])


def fuzzy_eso_blf_reset(state: Floats, constants: Floats, pressure_pa: float, applied_pa: float) -> None:
    """`FuzzyEsoBlf.reset`, bumpless: the observer starts at the measured pressure, u at the applied one."""
    state[_X1] = pressure_pa / PA_PER_BAR
    state[_X2] = state[_XE] = 0.0
    state[_U] = applied_pa / PA_PER_BAR * constants[_VALVE_C] / constants[_VALVE_A]


def fuzzy_eso_blf_tick(
    state: Floats,
    constants: Floats,
    work: Floats,
    n_plays: int,
    n_poly: int,
    n_rules: int,
    pressure_pa: float,
    force_ref_n: float,
    piston_velocity: float,
) -> np.ndarray:
    """One tick of the law: planner, fuzzy basis, observer, Eq. 20-22 with the barriers watched; updates
    `state` and the plays and theta in `work` in place; returns the setpoint [Pa] as a 1-element array."""
    # the constants as a tuple for the steps (`CONSTANTS` order): a tuple costs no reference counts
    # fmt: off
    k = (
        constants[0], constants[1], constants[2], constants[3], constants[4], constants[5], constants[6],
        constants[7], constants[8], constants[9], constants[10], constants[11], constants[12], constants[13],
        constants[14], constants[15], constants[16], constants[17], constants[18], constants[19], constants[20],
        constants[21], constants[22], constants[23], constants[24], constants[25],
    )
    # fmt: on
    _, theta, _, _, _, centres, _, phi = offsets(n_plays, n_poly, n_rules)
    x1 = pressure_pa / PA_PER_BAR
    y_d, yd_rate, yd_accel = planned_pressure(state, k, work, n_plays, n_poly, n_rules, force_ref_n, piston_velocity)
    fuzzy_basis_into(work, centres, phi, n_rules, x1, state[_X2])
    fuzzy = float(np.dot(work[theta : theta + n_rules], work[phi : phi + n_rules]))  # th^' phi
    x1_hat, x2, xe = observer_step(state[_X1], state[_X2], state[_XE], x1, state[_U], fuzzy, k)
    state[_X1], state[_X2], state[_XE] = x1_hat, x2, xe
    z1 = x1 - y_d  # the barriers watched: the smallest margin and the violations, for `report()`
    state[_MARGIN_Z1] = min(state[_MARGIN_Z1], k[_MB1] - abs(z1))
    if abs(z1) >= k[_MB1]:
        state[_VIOLATIONS_Z1] += 1.0
    alpha, dalpha_dx1 = virtual_control(k, z1, yd_rate)
    z2 = x2 - alpha
    state[_MARGIN_Z2] = min(state[_MARGIN_Z2], k[_MB2] - abs(z2))
    if abs(z2) >= k[_MB2]:
        state[_VIOLATIONS_Z2] += 1.0
    u, z2, g2 = control_input(k, x1, x2, xe, x1_hat, fuzzy, z2, dalpha_dx1, yd_rate, yd_accel)
    adapt(work, theta, phi, n_rules, k, z2, g2)
    u = min(max(u, k[_U_MIN]), k[_U_MAX])
    state[_U] = u
    state[_STEPS] += 1.0
    state[_ERROR_SQ] += squared(x1 - x1_hat, k[_TWO])
    out = np.empty(1)
    out[0] = u * k[_VALVE_A] / k[_VALVE_C] * PA_PER_BAR
    return out
