"""The `lqr` law's per-tick equations (`gains: designed`): one source for the law object and the compiled loop.

`pam_control.laws.lqr.LqrLaw` calls these functions as plain Python on lists; the compiled in-process
loop (`pam_loop.fastloop`) runs `lqr_tick` compiled by numba on float64 arrays. The feed-forward is
the design model's rest pressures at the measured angles (`DualPamArmModel.equilibrium_pressures`,
the same operations; the target's pressures where the muscles cannot hold the pose or the geometry
fails, where the model raises ValueError), then `ff - K (x - x*)` with `np.dot` (BLAS dgemv, as
numpy's `@`). Divisions by zero give IEEE's inf/NaN as numpy floats do (`ieee_divide`), except those
Python raises ZeroDivisionError for in the model (a zero spring or muscle length), raised here too:
the compiled loop then leaves the run to the Python loop. Checked bit for bit by
`test/pam_tools/test_fastloop.py`.

The arrays: `law` = K (2 x 4, row-major), the target state (4), the target's pressures (2); `design` =
the design model's geometry in `pam_sim.kernels.ARM_CONSTANTS` order (`DualPamArmModel._kernel_constants`);
`muscles` = its two muscles' laws in `MUSCLE_COEFFICIENTS` order.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pam_control.compiled import kernel_step
from pam_interfaces.units import PA_PER_BAR

Floats = Any  # a list of Python floats (the law object) or a float64 array (compiled)

# law constants: K (2 x 4, row-major), then the target state (4), then the target's pressures (2)
K, TARGET, U_TARGET = slice(0, 8), slice(8, 12), slice(12, 14)
_GRAVITY2, _GRAVITY1, _R, _LX1, _LX2, _A1, _A2, _RLX1, _RLX2 = 10, 11, 13, 14, 15, 16, 17, 18, 19
_SUM1, _SUM2, _TWO1, _TWO2, _LEN1, _LEN2, _K1, _K2 = 20, 21, 22, 23, 24, 25, 26, 27


@kernel_step
def ieee_divide(a: float, b: float) -> float:
    """a / b as numpy's float64 divides: +-inf or NaN for b == 0 (Python's float division raises)."""
    if b != 0.0:
        return a / b
    if math.isnan(a):
        return a  # NaN / 0 is that NaN
    if a == 0.0:
        return math.inf * b  # inf * 0 at run time: the CPU's default NaN, as 0 / 0 gives it
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


# The per-tick steps take scalars: each array handed to an inlined step costs the compiled loop a
# reference count taken and dropped (atomic operations).


@kernel_step
def spring_square(th: float, a: float, total: float, two: float) -> float:
    """A joint's spring length squared at angle th (`DualPamArmModel.spring_length`, before its root)."""
    return total - two * math.cos(a + th)


@kernel_step
def spring_torque(square: float, th: float, r: float, lx: float, a: float, length: float, k: float) -> float:
    """The torque of a joint's extension spring, its length squared `square` (`spring_torque`)."""
    ls = math.sqrt(square)
    if ls == 0.0:
        raise ZeroDivisionError("float division by zero")
    return -k * (ls - length) * r * lx * math.sin(th + a) / ls


@kernel_step
def muscle_pressure(
    th: float,
    need: float,
    a: float,
    rlx: float,
    total: float,
    two: float,
    length: float,
    f0: float,
    f1: float,
    s0: float,
    s1: float,
    s2: float,
    s3: float,
) -> tuple[bool, float]:
    """(ok, gauge pressure [Pa]) a muscle needs for the torque `need` at rest at angle th (the inverted
    muscle law of `equilibrium_pressures`, its coefficients f0 .. s3); not ok where it would have to push
    or its length squared is negative."""
    square = total - two * math.cos(a - th)  # muscle_length
    if square < 0.0:
        return False, 0.0
    lp = math.sqrt(square)
    if lp == 0.0:
        raise ZeroDivisionError("float division by zero")
    arm = rlx * math.sin(a - th) / lp  # moment_arm
    x = length - lp
    force = ieee_divide(need, arm)
    if force < 0.0:  # "muscle i would have to push"
        return False, 0.0
    return True, ieee_divide(force - f0 + s0 * x + s2 * x * x, f1 - s1 * x - s3 * x * x) * PA_PER_BAR


@kernel_step
def feedforward(law: Floats, design: Floats, muscles: Floats, th1: float, th2: float) -> tuple[float, float]:
    """The pressures [Pa] that hold the design model at rest at (th1, th2) (`LqrLaw.feedforward`):
    gravity minus the springs' torques per joint, each muscle's pressure for it; the target's pressures
    where the model's math raises ValueError (an infinite angle, a root of a negative length squared)
    or a muscle would have to push."""
    d, m = design, muscles  # MUSCLE_COEFFICIENTS: f0, f1, s0, s1, s2, s3, d0, d1 per muscle
    if math.isinf(th1) or math.isinf(th2) or math.isinf(th1 + th2):  # math.sin / cos raise
        return law[12], law[13]
    square1, square2 = spring_square(th1, d[_A1], d[_SUM1], d[_TWO1]), spring_square(th2, d[_A2], d[_SUM2], d[_TWO2])
    if square1 < 0.0 or square2 < 0.0:  # math.sqrt raises
        return law[12], law[13]
    g2 = d[_GRAVITY2] * math.sin(th1 + th2)  # gravity
    g1 = d[_GRAVITY1] * math.sin(th1) + g2
    need1 = g1 - spring_torque(square1, th1, d[_R], d[_LX1], d[_A1], d[_LEN1], d[_K1])
    need2 = g2 - spring_torque(square2, th2, d[_R], d[_LX2], d[_A2], d[_LEN2], d[_K2])
    p2 = 0.0
    ok, p1 = muscle_pressure(
        th1, need1, d[_A1], d[_RLX1], d[_SUM1], d[_TWO1], d[_LEN1], m[0], m[1], m[2], m[3], m[4], m[5]
    )
    if ok:
        ok, p2 = muscle_pressure(
            th2, need2, d[_A2], d[_RLX2], d[_SUM2], d[_TWO2], d[_LEN2], m[8], m[9], m[10], m[11], m[12], m[13]
        )
    if not ok:
        return law[12], law[13]
    return p1, p2


def lqr_tick(law: Floats, design: Floats, muscles: Floats, th1: float, th2: float, w1: float, w2: float) -> np.ndarray:
    """The setpoint [Pa, Pa] of `LqrLaw.compute` for measured angles and rates: the feed-forward
    minus K (x - x*)."""
    ff = np.empty(2)
    ff[0], ff[1] = feedforward(law, design, muscles, th1, th2)
    gain = np.empty((2, 4))  # C order, as LqrLaw.k (the compiled loop checks it)
    for i in range(2):
        for j in range(4):
            gain[i, j] = law[4 * i + j]
    error = np.empty(4)
    error[0], error[1], error[2], error[3] = th1 - law[8], th2 - law[9], w1 - law[10], w2 - law[11]
    return ff - np.dot(gain, error)
