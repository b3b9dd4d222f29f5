"""numba form of one `lqr` law tick (`LqrLaw.compute` with `gains: designed`), for the compiled in-process loop.

`pam_control.laws.lqr` stays the law; this is its per-tick arithmetic, operation for operation:
the feed-forward `DualPamArmModel.equilibrium_pressures` of the law's design model at the measured
angles (the target's pressures where that raises ValueError: a pose no muscle can hold, or a math
domain error), then `ff - K @ error` with `np.dot` (the BLAS dgemv numpy's `@` calls; checked bit for
bit by `test/pam_tools/test_fastloop.py`). The design model's geometry comes in
`pam_sim.kernels.ARM_CONSTANTS` order (`DualPamArmModel._kernel_constants`), its muscles in
`MUSCLE_COEFFICIENTS` order. Where Python would raise something else (a float division by zero)
this raises ZeroDivisionError and the compiled loop leaves the run to the Python loop. A change to
`LqrLaw.compute` / `feedforward` or to the model's `equilibrium_pressures`, `gravity`,
`spring_torque`, `moment_arm`, `muscle_length` must be made here too; that test fails until both agree.
"""

from __future__ import annotations

import math

import numpy as np

from pam_interfaces.units import PA_PER_BAR

# law constants: K (2 x 4, row-major), then the target state (4), then the target's pressures (2)
K, TARGET, U_TARGET = slice(0, 8), slice(8, 12), slice(12, 14)


def lqr_tick(
    law: np.ndarray, design: np.ndarray, muscles: np.ndarray, th1: float, th2: float, w1: float, w2: float
) -> np.ndarray:
    """The setpoint [Pa, Pa] of `LqrLaw.compute` for measured angles and rates: the feed-forward
    (`LqrLaw.feedforward`: `equilibrium_pressures(theta)`, the target's pressures where it raises
    ValueError), minus K (x - x*)."""
    ff = np.empty(2)
    held = False  # equilibrium_pressures raised ValueError: the target's pressures
    r, lx1, lx2, a1, a2 = design[13], design[14], design[15], design[16], design[17]
    rlx1, rlx2, sum1, sum2, two1, two2 = design[18], design[19], design[20], design[21], design[22], design[23]
    len1, len2, k1, k2 = design[24], design[25], design[26], design[27]
    gravity2, gravity1 = design[10], design[11]
    square1 = square2 = 1.0
    if math.isinf(th1) or math.isinf(th2) or math.isinf(th1 + th2):  # math.sin / cos raise: ValueError
        held = True
    else:
        square1, square2 = sum1 - two1 * math.cos(a1 + th1), sum2 - two2 * math.cos(a2 + th2)  # spring_length
        held = square1 < 0.0 or square2 < 0.0  # math.sqrt raises: ValueError
    if not held:
        g2 = gravity2 * math.sin(th1 + th2)  # gravity
        g1 = gravity1 * math.sin(th1) + g2
        ls1, ls2 = math.sqrt(square1), math.sqrt(square2)
        if ls1 == 0.0 or ls2 == 0.0:
            raise ZeroDivisionError("float division by zero")
        need1 = g1 - -k1 * (ls1 - len1) * r * lx1 * math.sin(th1 + a1) / ls1  # gravity - spring_torque
        need2 = g2 - -k2 * (ls2 - len2) * r * lx2 * math.sin(th2 + a2) / ls2
        for i in range(2):
            th, need, a, rlx, total, two, length = th1, need1, a1, rlx1, sum1, two1, len1
            if i == 1:
                th, need, a, rlx, total, two, length = th2, need2, a2, rlx2, sum2, two2, len2
            square = total - two * math.cos(a - th)  # muscle_length
            if square < 0.0:
                held = True
                break
            lp = math.sqrt(square)
            if lp == 0.0:
                raise ZeroDivisionError("float division by zero")
            arm = rlx * math.sin(a - th) / lp  # moment_arm
            x = length - lp
            force = need / arm  # a numpy float there: / 0 is inf, no error
            if force < 0.0:  # "muscle i would have to push": ValueError
                held = True
                break
            m = 8 * i  # MUSCLE_COEFFICIENTS: f0, f1, s0, s1, s2, s3, d0, d1
            f0, f1, s0, s1, s2, s3 = (
                muscles[m],
                muscles[m + 1],
                muscles[m + 2],
                muscles[m + 3],
                muscles[m + 4],
                muscles[m + 5],
            )
            ff[i] = (force - f0 + s0 * x + s2 * x * x) / (f1 - s1 * x - s3 * x * x) * PA_PER_BAR
    if held:
        ff[0], ff[1] = law[12], law[13]
    gain = np.empty((2, 4))  # C order, as LqrLaw.k (the fast path checks it)
    for i in range(2):
        for j in range(4):
            gain[i, j] = law[4 * i + j]
    error = np.empty(4)
    error[0], error[1], error[2], error[3] = th1 - law[8], th2 - law[9], w1 - law[10], w2 - law[11]
    return ff - np.dot(gain, error)
