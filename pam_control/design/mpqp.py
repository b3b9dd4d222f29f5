"""Multiparametric QP: explicit solution by region exploration (facet crossing), scipy HiGHS LPs + daqp QPs.

Problem, for a parameter theta in the polytope {theta_a theta <= theta_b}:

    min_U  1/2 U'HU + (F theta + c)'U + 1/2 theta'Y theta + y'theta + y0   s.t.  G U <= w + S theta

Method (the geometric mpQP algorithm of Bemporad, Morari, Dua, Pistikopoulos 2002, with the
facet-stepping of Tondel et al. 2003):
1. Rows of [G, -S] <= w that no (U, theta) can make active (LP per row) and duplicates are
   removed (`removed_rows`).
2. From a point inside the feasible parameter set, the QP is solved (daqp through casadi), its
   active set A read off the multipliers, and the KKT conditions give the affine law
   U(theta) = K theta + k on the critical region {lambda_A(theta) >= 0, G_I U(theta) <= w_I + S_I theta}.
   Degenerate points (weakly active rows, or more active rows than LICQ allows) try the
   sets between the strongly active and all active rows until one gives a full-dimensional
   region holding the point (`degenerate` counts them).
3. Each facet of a region (a row whose facet has a positive Chebyshev radius; the others are
   redundant and dropped) is crossed by a small step from its centre; a feasible point there
   not yet covered seeds the next region. The union then covers the feasible parameter set
   up to steps of `step`; `coverage_check` samples it and reports any point that is feasible
   but in no region (a gap).
Parameters are scaled to the box of the parameter set inside, so tolerances are relative.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
from scipy.optimize import linprog

_TOL = 1e-9


@dataclass
class MpQp:
    """The problem data (see the module docstring); theta_a theta <= theta_b bounds the parameter set."""

    h: np.ndarray
    f: np.ndarray
    c: np.ndarray
    y: np.ndarray
    yl: np.ndarray
    y0: float
    g: np.ndarray
    w: np.ndarray
    s: np.ndarray
    theta_a: np.ndarray
    theta_b: np.ndarray

    @property
    def n_u(self) -> int:
        return self.h.shape[0]

    @property
    def n_theta(self) -> int:
        return self.f.shape[1]

    def objective(self, u: np.ndarray, theta: np.ndarray) -> float:
        """J(U, theta), the full cost (the theta-only part included: it differs between problems)."""
        return float(
            0.5 * u @ self.h @ u
            + (self.f @ theta + self.c) @ u
            + 0.5 * theta @ self.y @ theta
            + self.yl @ theta
            + self.y0
        )


@dataclass
class Region:
    """theta with a theta <= b gets U = gain theta + offset; value(theta) = 1/2 theta'P theta + p'theta + p0."""

    a: np.ndarray
    b: np.ndarray
    gain: np.ndarray
    offset: np.ndarray
    value_p: np.ndarray
    value_q: np.ndarray
    value_r: float
    active: tuple[int, ...]

    def contains(self, theta: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.a @ theta <= self.b + tol))

    def value(self, theta: np.ndarray) -> float:
        return float(0.5 * theta @ self.value_p @ theta + self.value_q @ theta + self.value_r)


@dataclass
class MpQpSolution:
    """Regions of one mpQP and what the build saw."""

    regions: list[Region]
    removed_rows: int = 0
    degenerate: int = 0
    gaps: list[np.ndarray] = field(default_factory=list)
    qps_solved: int = 0


def chebyshev(
    a: np.ndarray, b: np.ndarray, a_eq: np.ndarray | None = None, b_eq: np.ndarray | None = None, cap: float = 1.0
) -> tuple[float, np.ndarray | None]:
    """(radius, centre) of the largest ball in {a x <= b, a_eq x = b_eq}; radius -1 when empty.

    With one equality row the ball lies in its hyperplane: the rows' norms are those of their
    components in the hyperplane (a facet's own Chebyshev ball)."""
    n = a.shape[1]
    if a_eq is None:
        norms = np.linalg.norm(a, axis=1)
    else:
        normal = a_eq[0] / np.linalg.norm(a_eq[0])
        norms = np.linalg.norm(a - np.outer(a @ normal, normal), axis=1)
    result = linprog(
        np.r_[np.zeros(n), -1.0],
        A_ub=np.c_[a, norms],
        b_ub=b,
        A_eq=None if a_eq is None else np.c_[a_eq, np.zeros(len(a_eq))],
        b_eq=b_eq,
        bounds=[(None, None)] * n + [(0.0, cap)],
        method="highs",
    )
    if result.status != 0:
        return -1.0, None
    return float(result.x[-1]), result.x[:n]  # type: ignore[index]  # x is an array at status 0


class _Scaled:
    """The problem in scaled parameters theta = centre + half * t, rows normalised."""

    def __init__(self, p: MpQp) -> None:
        n_t = p.n_theta
        lo, hi = np.empty(n_t), np.empty(n_t)
        for i in range(n_t):
            for sign, store in ((1.0, hi), (-1.0, lo)):
                r = linprog(
                    -sign * np.eye(n_t)[i], A_ub=p.theta_a, b_ub=p.theta_b, bounds=[(None, None)] * n_t, method="highs"
                )
                if r.status != 0:
                    raise ValueError("the parameter set must be a non-empty bounded polytope")
                store[i] = r.x[i]  # type: ignore[index]  # x is an array at status 0
        self.centre, self.half = (hi + lo) / 2.0, np.maximum((hi - lo) / 2.0, 1e-12)
        d = np.diag(self.half)
        scale = 1.0 / max(float(np.max(np.abs(p.h))), 1e-300)  # the minimiser does not change
        self.h, self.f = p.h * scale, p.f @ d * scale
        self.c = (p.c + p.f @ self.centre) * scale
        g, s, w = p.g, p.s @ d, p.w + p.s @ self.centre
        row = np.linalg.norm(np.c_[g, s], axis=1)
        self.g, self.s, self.w = g / row[:, None], s / row[:, None], w / row
        self.ta, self.tb = p.theta_a @ d, p.theta_b - p.theta_a @ self.centre
        norms = np.linalg.norm(self.ta, axis=1)
        self.ta, self.tb = self.ta / norms[:, None], self.tb / norms
        self.p = p

    def to_theta(self, t: np.ndarray) -> np.ndarray:
        return self.centre + self.half * t

    def to_t(self, theta: np.ndarray) -> np.ndarray:
        return (theta - self.centre) / self.half


def remove_redundant_rows(p: MpQp) -> tuple[MpQp, int]:
    """Drop rows of G U <= w + S theta that cannot be active on the parameter set, and duplicates."""
    joint = np.c_[p.g, -p.s]
    norms = np.linalg.norm(joint, axis=1)
    keep: list[int] = []
    seen: list[np.ndarray] = []
    n_u, n_t = p.n_u, p.n_theta
    box = np.c_[np.zeros((len(p.theta_b), n_u)), p.theta_a]
    for i in range(len(p.w)):
        if norms[i] < 1e-14:
            if p.w[i] < -1e-12:
                raise ValueError(f"constraint row {i} is infeasible for every parameter")
            continue
        row = np.r_[joint[i], p.w[i]] / norms[i]
        if any(np.allclose(row, other, atol=1e-12) for other in seen):
            continue
        others = [j for j in range(len(p.w)) if j != i]
        r = linprog(
            -joint[i],
            A_ub=np.vstack([joint[others], box]),
            b_ub=np.r_[p.w[others], p.theta_b],
            bounds=[(None, None)] * (n_u + n_t),
            method="highs",
        )
        if r.status == 0 and -r.fun <= p.w[i] - 1e-9 * norms[i]:  # type: ignore[operator]  # a float at status 0
            continue  # never reaches its bound
        keep.append(i)
        seen.append(row)
    removed = len(p.w) - len(keep)
    reduced = MpQp(p.h, p.f, p.c, p.y, p.yl, p.y0, p.g[keep], p.w[keep], p.s[keep], p.theta_a, p.theta_b)
    return reduced, removed


class _Qp:
    """The QP at one parameter: casadi daqp, then the active set polished from the KKT system."""

    def __init__(self, q: _Scaled) -> None:
        import casadi

        self.q = q
        self.solver = casadi.conic(
            "mpqp",
            "daqp",
            {"h": casadi.DM(q.h).sparsity(), "a": casadi.DM(q.g).sparsity()},
            {"print_time": False, "error_on_fail": False},
        )

    def solve(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        q = self.q
        result = self.solver(h=q.h, g=q.f @ t + q.c, a=q.g, lba=-np.inf, uba=q.w + q.s @ t)
        if not self.solver.stats()["success"]:
            return None
        u = np.asarray(result["x"]).ravel()
        if np.max(q.g @ u - q.w - q.s @ t) > 1e-7:
            return None
        return u, np.asarray(result["lam_a"]).ravel()


def _law(q: _Scaled, active: tuple[int, ...]) -> tuple[np.ndarray, ...] | None:
    """(u gain, u offset, lambda gain, lambda offset) of an active set in scaled parameters, None if not LICQ."""
    h_inv = np.linalg.inv(q.h)
    n_u, n_t = q.h.shape[0], q.f.shape[1]
    if not active:
        return -h_inv @ q.f, -h_inv @ q.c, np.zeros((0, n_t)), np.zeros(0)
    idx = list(active)
    ga = q.g[idx]
    if len(idx) > n_u or np.linalg.matrix_rank(ga, tol=1e-10) < len(idx):
        return None
    m_inv = np.linalg.inv(ga @ h_inv @ ga.T)
    lam_gain = -m_inv @ (q.s[idx] + ga @ h_inv @ q.f)
    lam_offset = -m_inv @ (q.w[idx] + ga @ h_inv @ q.c)
    return -h_inv @ (q.f + ga.T @ lam_gain), -h_inv @ (q.c + ga.T @ lam_offset), lam_gain, lam_offset


def _region_rows(q: _Scaled, active: tuple[int, ...], law: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    u_gain, u_offset, lam_gain, lam_offset = law
    inactive = [i for i in range(len(q.w)) if i not in active]
    a = np.vstack([q.g[inactive] @ u_gain - q.s[inactive], -lam_gain, q.ta])
    b = np.r_[q.w[inactive] - q.g[inactive] @ u_offset, lam_offset, q.tb]
    norms = np.linalg.norm(a, axis=1)
    keep = norms > 1e-12
    if np.any(b[~keep] < -1e-9):
        return np.zeros((1, a.shape[1])), np.array([-1.0])
    return a[keep] / norms[keep, None], b[keep] / norms[keep]


def _facets(a: np.ndarray, b: np.ndarray, min_radius: float) -> list[tuple[np.intp, np.ndarray]]:
    """(row, facet centre) of every row that bounds a facet (in scaled parameters); the others are redundant."""
    # a row that cannot reach its bound anywhere in the scaled parameter box [-1, 1]^n (the region
    # lies in it: its rows include the parameter set's) bounds no facet; this prefilter replaces
    # 2 n bounding-box LPs per region (same regions, 12 % less CPU on 6 sequence problems of E = 6, N = 3)
    box = np.ones(a.shape[1]) + 1e-9
    reach = np.abs(a) @ box
    out = []
    for i in np.nonzero(reach >= b - 1e-12)[0]:
        others = np.arange(len(b)) != i
        radius, centre = chebyshev(a[others], b[others], a[i : i + 1], b[i : i + 1])
        if radius > min_radius and centre is not None:
            out.append((i, centre))
    return out


def solve_mpqp(
    problem: MpQp,
    step: float = 1e-5,
    min_radius: float = 1e-7,
    max_regions: int = 20000,
    seeds: np.ndarray | None = None,
) -> MpQpSolution:
    """Explicit solution over the feasible part of the parameter set (see the module docstring)."""
    reduced, removed = remove_redundant_rows(problem)
    q = _Scaled(reduced)
    qp = _Qp(q)
    solution = MpQpSolution([], removed_rows=removed)
    scaled_regions: list[tuple[np.ndarray, np.ndarray]] = []
    start = _feasible_start(q)
    if start is None:
        return solution  # empty feasible parameter set
    queue: deque[np.ndarray] = deque([start])
    if seeds is not None:
        queue.extend(q.to_t(s) for s in seeds)

    def covered(t: np.ndarray) -> bool:
        return any(np.all(a @ t <= b + 1e-10) for a, b in scaled_regions)

    while queue and len(scaled_regions) < max_regions:
        t = queue.popleft()
        if np.any(q.ta @ t > q.tb + 1e-12) or covered(t):
            continue
        solved = qp.solve(t)
        solution.qps_solved += 1
        if solved is None:
            continue  # outside the feasible parameter set: a facet on its boundary
        candidates, degenerate = _candidate_sets(q, t, *solved)
        found = _first_region(q, t, candidates, min_radius)
        if found is None:
            solution.gaps.append(q.to_theta(t))
            continue
        solution.degenerate += int(degenerate)
        active, law, a, b, facets = found
        scaled_regions.append((a, b))
        solution.regions.append(_unscale(q, active, law, a, b))
        for normal, (_, facet_centre) in zip(a, facets, strict=True):  # a keeps the facet rows, in order
            queue.append(facet_centre + step * normal)  # rows are unit normals: one step outwards
    return solution


def _feasible_start(q: _Scaled) -> np.ndarray | None:
    """A point inside the feasible parameter set (the Chebyshev centre in (U, t), its t part), None if empty."""
    n_u = q.h.shape[0]
    joint_a = np.vstack([np.c_[q.g, -q.s], np.c_[np.zeros((len(q.tb), n_u)), q.ta]])
    radius, centre = chebyshev(joint_a, np.r_[q.w, q.tb], cap=10.0)
    if radius <= 0 or centre is None:
        return None
    return centre[n_u:]


def _candidate_sets(q: _Scaled, t: np.ndarray, u: np.ndarray, lam: np.ndarray) -> tuple[list[tuple[int, ...]], bool]:
    """Active sets to try at t, strongly active first, and whether t is degenerate (module docstring, step 2)."""
    slack = q.w + q.s @ t - q.g @ u
    strong = tuple(int(i) for i in np.nonzero(lam > 1e-9)[0])
    weak = tuple(int(i) for i in np.nonzero((slack < 1e-7) & (lam <= 1e-9))[0])
    candidates = [strong] if _law(q, strong) is not None else []
    degenerate = bool(weak) or not candidates
    if degenerate:
        pool = sorted(set(strong) | set(weak))
        candidates += [c for size in range(len(pool) + 1) for c in combinations(pool, size) if c != strong]
    return candidates, degenerate


_Found = tuple[tuple[int, ...], tuple[np.ndarray, ...], np.ndarray, np.ndarray, list[tuple[np.intp, np.ndarray]]]


def _first_region(q: _Scaled, t: np.ndarray, candidates: list[tuple[int, ...]], min_radius: float) -> _Found | None:
    """(active set, law, facet rows a, b, facets) of the first candidate giving a full-dimensional region at t."""
    for active in candidates[:200]:
        law = _law(q, active)
        if law is None:
            continue
        a, b = _region_rows(q, active, law)
        if np.max(a @ t - b) > 1e-6:
            continue
        facets = _facets(a, b, min_radius)
        if not facets:
            continue
        rows = [i for i, _ in facets]
        radius, _ = chebyshev(a[rows], b[rows])
        if radius > min_radius:
            return active, law, a[rows], b[rows], facets
    return None


def _unscale(q: _Scaled, active: tuple[int, ...], law: tuple[np.ndarray, ...], a: np.ndarray, b: np.ndarray) -> Region:
    """Region and law in the caller's parameters theta (t = (theta - centre) / half)."""
    u_gain_t, u_offset_t = law[0], law[1]
    inv_half = 1.0 / q.half
    gain = u_gain_t * inv_half[None, :]
    offset = u_offset_t - gain @ q.centre
    a_theta = a * inv_half[None, :]
    b_theta = b + a_theta @ q.centre
    norms = np.linalg.norm(a_theta, axis=1)
    p = q.p
    value_p = gain.T @ p.h @ gain + p.f.T @ gain + gain.T @ p.f + p.y
    value_q = gain.T @ p.h @ offset + p.f.T @ offset + gain.T @ p.c + p.yl
    value_r = float(0.5 * offset @ p.h @ offset + p.c @ offset + p.y0)
    return Region(a_theta / norms[:, None], b_theta / norms, gain, offset, value_p, value_q, value_r, active)


def coverage_check(
    problem: MpQp, solution: MpQpSolution, samples: int, rng: np.random.Generator, tol: float = 1e-7
) -> tuple[int, int, list[np.ndarray]]:
    """(feasible samples, samples in no region, the gap points) over random points of the parameter set."""
    q = _Scaled(problem)
    qp = _Qp(q)
    feasible, gaps = 0, []
    drawn = 0
    while drawn < samples:
        t = rng.uniform(-1.0, 1.0, problem.n_theta)
        if np.any(q.ta @ t > q.tb):
            continue
        drawn += 1
        if qp.solve(t) is None:
            continue
        feasible += 1
        theta = q.to_theta(t)
        if not any(r.contains(theta, tol) for r in solution.regions):
            gaps.append(theta)
    return feasible, len(gaps), gaps
