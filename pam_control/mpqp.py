"""Multiparametric QP by active-set enumeration, on scipy's HiGHS LPs (no restricted licence).

Problem, for a parameter theta in a box:   min_U 1/2 U'HU + theta'F'U   s.t.  G U <= w + S theta

For each candidate active set A (explored in increasing size; a set whose equality-constrained
feasible set is empty is pruned with all its supersets), the KKT conditions give the affine
law U(theta) = -H^-1 (F theta + G_A' lambda(theta)), lambda affine in theta, valid on the
polyhedron {lambda >= 0, G U(theta) <= w + S theta}. Regions with a positive Chebyshev
radius are kept. This is the explicit solution (CFTOC paper Eq. 18) of one QP.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.optimize import linprog


@dataclass
class Region:
    """theta with a @ theta <= b gets U(theta) = gain @ theta + offset (all inputs of the horizon)."""

    a: np.ndarray
    b: np.ndarray
    gain: np.ndarray
    offset: np.ndarray
    active: tuple[int, ...]


@dataclass
class ExplicitSolution:
    """Regions stacked for vectorised point location."""

    regions: list[Region]

    def __post_init__(self) -> None:
        self.a = np.vstack([r.a for r in self.regions])
        self.b = np.concatenate([r.b for r in self.regions])
        self.starts = np.cumsum([0] + [len(r.b) for r in self.regions])[:-1]
        self.gains = np.stack([r.gain[0] for r in self.regions])
        self.offsets = np.array([r.offset[0] for r in self.regions])

    def locate(self, theta: np.ndarray) -> int:
        """Index of the region containing theta (the least-violated one if on a seam or outside)."""
        slack = self.a @ theta - self.b
        worst = np.maximum.reduceat(slack, self.starts)
        return int(np.argmin(worst))

    def first_input(self, theta: np.ndarray) -> float:
        """u_0(theta), the receding-horizon input."""
        i = self.locate(theta)
        return float(self.gains[i] @ theta + self.offsets[i])


def _chebyshev_radius(a: np.ndarray, b: np.ndarray) -> float:
    norms = np.linalg.norm(a, axis=1)
    keep = norms > 1e-12
    if np.any(b[~keep] < -1e-9):
        return -1.0
    a, b, norms = a[keep], b[keep], norms[keep]
    n = a.shape[1]
    result = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.c_[a, norms], b_ub=b,
                     bounds=[(None, None)] * n + [(0.0, 1.0)], method="highs")
    return float(result.x[-1]) if result.status == 0 else -1.0


def solve_mpqp(h: np.ndarray, f: np.ndarray, g: np.ndarray, w: np.ndarray, s: np.ndarray,
               theta_box: tuple[np.ndarray, np.ndarray], max_active: int | None = None,
               min_radius: float = 1e-7) -> ExplicitSolution:
    """Explicit solution of the mpQP over the parameter box (lower, upper)."""
    n_u, n_c = h.shape[0], g.shape[0]
    n_t = f.shape[1]
    lower, upper = theta_box
    box_a = np.vstack([np.eye(n_t), -np.eye(n_t)])
    box_b = np.r_[upper, -lower]
    h_inv = np.linalg.inv(h)
    regions: list[Region] = []
    infeasible: list[frozenset[int]] = []
    max_active = n_u if max_active is None else max_active

    def equality_feasible(active: tuple[int, ...]) -> bool:
        # exists (theta, U) in box with G U <= w + S theta and G_A U = w_A + S_A theta
        a_ub = np.vstack([np.c_[-s, g], np.c_[box_a, np.zeros((2 * n_t, n_u))]])
        b_ub = np.r_[w, box_b]
        idx = list(active)
        a_eq = np.c_[-s[idx], g[idx]] if idx else None
        b_eq = w[idx] if idx else None
        result = linprog(np.zeros(n_t + n_u), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                         bounds=[(None, None)] * (n_t + n_u), method="highs")
        return result.status == 0

    for size in range(max_active + 1):
        for active in combinations(range(n_c), size):
            key = frozenset(active)
            if any(bad <= key for bad in infeasible):
                continue
            idx = list(active)
            if size and np.linalg.matrix_rank(g[idx]) < size:
                continue
            if not equality_feasible(active):
                infeasible.append(key)
                continue
            if size:
                ga = g[idx]
                m = ga @ h_inv @ ga.T
                m_inv = np.linalg.inv(m)
                lam_gain = -m_inv @ (s[idx] + ga @ h_inv @ f)
                lam_offset = -m_inv @ w[idx]
                u_gain = -h_inv @ (f + ga.T @ lam_gain)
                u_offset = -h_inv @ (ga.T @ lam_offset)
            else:
                lam_gain, lam_offset = np.zeros((0, n_t)), np.zeros(0)
                u_gain, u_offset = -h_inv @ f, np.zeros(n_u)
            inactive = [i for i in range(n_c) if i not in active]
            # primal: G_i U(theta) <= w_i + S_i theta ; dual: lambda(theta) >= 0
            a_reg = np.vstack([g[inactive] @ u_gain - s[inactive], -lam_gain, box_a])
            b_reg = np.r_[w[inactive] - g[inactive] @ u_offset, lam_offset, box_b]
            if _chebyshev_radius(a_reg, b_reg) > min_radius:
                regions.append(Region(a_reg, b_reg, u_gain, u_offset, active))
    return ExplicitSolution(regions)
