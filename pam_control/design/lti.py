"""Linear design numerics shared by the model-based laws (no rclpy): ZOH discretisation, discrete LQR.

`lqr` (dual-PAM paper Eq. 26-28 at the control period) and the PWA CFTOC (CFTOC paper Eq. 15,
each subsystem with its affine term at Ts) discretise through `zero_order_hold`, which is
`scipy.signal.cont2discrete(..., method="zoh")`: one matrix exponential of [[A, B], [0, 0]] dt.
python-control's `c2d` and `dlqr` would do the same on top of scipy and add a dependency, so
scipy is called directly (the results equal expm of the block matrix to the last bit: test_lti).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete


def zero_order_hold(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of x' = A x + B u with u held over each period: Ad = e^(A T), Bd = int_0^T e^(A s) ds B."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n, m = b.shape
    ad, bd, *_ = cont2discrete((a, b, np.zeros((0, n)), np.zeros((0, m))), period_s, method="zoh")
    return ad, bd


def dlqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K of u = -K x for x(k+1) = A x + B u and cost sum x'Qx + u'Ru."""
    p = solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
