"""The CFTOC paper's PWA model and its constrained finite-time optimal control problem (no rclpy).

PWA model (CFTOC paper Eq. 9-15), per mode (inflation / deflation) and subsystem j:
    M x'' + D_j x' + Q_j x = Q_j x_op_j + R_j (P - P_op_j)      (Eq. 10, P the absolute gauge pressure)
discretised at Ts with zero-order hold (Eq. 15) WITH the affine term:
    s(k+1) = Ad_j s(k) + Bd_j P(k) + gd_j,    s = [x, x'],  P in kPa
valid while x(k) lies in subsystem j's interval (the guard, Eq. 16: "the guard functions for
x_j in the j-th operating region are the corresponding boundaries of the region").

CFTOC (Eq. 17) with P(k) = P_o + dP(k) (Fig. 4: feed-forward P_o of Eq. 5 plus the CFTOC's dP):
    min_{dP(0..N-1)}  sum_k [ (s_k - s_ref)' (V + Vy) (s_k - s_ref) + U dP_k^2 ] + (s_N - s_ref)' W (s_N - s_ref)
    s.t. the guards select the subsystem of EVERY predicted step (x_k in the interval of j_k),
         |dP_k| <= 100 kPa (Section IV-B), 0 <= P_o + dP_k <= 600 kPa (the muscle's 0-6 bar),
         |P_k - P_(k-1)| <= slew Ts with P_(-1) the previous command (the rig's regulator slew),
         x_N in the PWA domain.
Parameter theta = [x, x', x_ref, P_o, P_prev] (m, m/s, m, kPa, kPa): one table for every reference.
Readings: V and Vy act on s - s_ref = [x - x_ref, x'] (y = C s with C = I, Eq. 13), as in absolute
coordinates V would pull the muscle to x = 0. U's exponent lost its sign in the extracted text
("U = 10 4"): read as 1e-4 per kPa^2. With U = 1e4 the unconstrained first-move gain (V = Vy = 1e6 I) is
7.8e-5 kPa per mm against 11.7 kPa per mm with 1e-4 (`unconstrained_gain_kpa_per_mm`): the CFTOC
would do nothing next to the feed-forward, which is not what Fig. 12-13 show. W: the paper prints W = 0 and says "the
invariant LQR terminal set is posed"; here W is the LQR cost-to-go bound of `terminal_weight`
(no terminal set: with N = 3 and |dP| <= 100 kPa a terminal set would leave most of the
0-90 mm range infeasible).
A switching sequence (j_0, ..., j_(N-1)) is one QP (one mpQP offline); the law is the
sequence of least cost among the feasible ones (the PWA CFTOC by enumeration, Borrelli 2003).

Long because: the PWA model (Eq. 9-16), the condensed CFTOC (Eq. 17) and the explicit table built
from it are one derivation that reads top to bottom; each step is its own function.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq, linprog

from pam_control.design.lti import zero_order_hold
from pam_control.design.mpqp import MpQp, Region, solve_mpqp

INFLATION, DEFLATION = 1, -1
THETA_NAMES = ("x_m", "velocity_m_s", "x_ref_m", "feedforward_kpa", "previous_kpa")


@dataclass(frozen=True, kw_only=True)
class PwaSettings:
    """What the PWA model and the CFTOC problem depend on (a subset of the law's block)."""

    operating_points: int
    horizon: int
    sample_time_s: float
    state_weight: tuple[float, ...]
    output_weight: tuple[float, ...]
    input_weight: float
    terminal: str
    input_bound_kpa: float
    pressure_max_kpa: float
    slew_kpa_per_s: float
    velocity_bound_m_s: float
    nominal_length_m: float
    initial_radius_m: float
    initial_braid_angle_rad: float
    mass_kg: float
    load_force_n: float
    table_pressure_pa: tuple[float, ...]
    spring_inflation_n_per_m: tuple[float, ...]
    damping_inflation_n_s_per_m: tuple[float, ...]
    spring_deflation_n_per_m: tuple[float, ...]
    damping_deflation_n_s_per_m: tuple[float, ...]


class Muscle:
    """The law's Eq. 1 and Eq. 5."""

    def __init__(self, c: PwaSettings) -> None:
        self.c = c
        self.area = math.pi * c.initial_radius_m**2
        self.a = 3.0 / math.tan(c.initial_braid_angle_rad) ** 2
        self.b = 1.0 / math.sin(c.initial_braid_angle_rad) ** 2

    def shape(self, x: float) -> float:
        return self.a * (1.0 - x / self.c.nominal_length_m) ** 2 - self.b

    def feedforward_pa(self, x: float, spring: float) -> float:
        """CFTOC paper Eq. 5: the pressure holding x with spring S."""
        return (spring * x + self.c.load_force_n) / (self.area * self.shape(x))

    def steady_state(self, pressure_pa: float, spring: float) -> float:
        """x solving Eq. 5 for a pressure (an open-loop steady state)."""
        if pressure_pa <= 0.0:
            return -self.c.load_force_n / spring
        return float(
            brentq(
                lambda x: self.area * pressure_pa * self.shape(x) - spring * x - self.c.load_force_n,
                -0.05,
                self.c.nominal_length_m * 0.5,
            )
        )


@dataclass
class Subsystem:
    """One PWA piece (Eq. 12-15) for x in [x_low, x_high] and one mode; P in kPa."""

    x_low: float
    x_high: float
    x_op: float
    p_op_pa: float
    spring: float
    damping: float
    ad: np.ndarray
    bd: np.ndarray  # (2,), per kPa of absolute pressure
    gd: np.ndarray  # (2,), the affine term of Eq. 12 after the hold

    def step(self, s: np.ndarray, pressure_kpa: float) -> np.ndarray:
        return self.ad @ s + self.bd * pressure_kpa + self.gd


def region_pressures(operating_points: int) -> tuple[list[float], list[float]]:
    """(boundary pressures, linearisation pressures) in Pa, as Section IV-B describes.

    E = 11: the text gives boundaries "from 0 to 600 kPa in intervals of 50 kPa" (13 values, 12
    intervals) and linearisation points 50, 125, 175, ..., 575 kPa; read as boundaries 0, 100, 150,
    ..., 600 kPa, so that each of the 11 points is the middle of its interval (50 in 0-100).
    """
    if operating_points == 6:
        return [0.0, *np.arange(1e5, 6e5 + 1, 1e5)], list(np.arange(0.5e5, 5.6e5, 1e5))
    return [0.0, *np.arange(1e5, 6e5 + 1, 0.5e5)], [0.5e5, *np.arange(1.25e5, 5.8e5, 0.5e5)]


def build_subsystems(c: PwaSettings, mode: int) -> list[Subsystem]:
    """The E subsystems of one mode with their affine terms, discretised at Ts."""
    muscle = Muscle(c)
    ps = np.asarray(c.table_pressure_pa)
    springs = np.asarray(c.spring_inflation_n_per_m if mode == INFLATION else c.spring_deflation_n_per_m)
    dampings = np.asarray(c.damping_inflation_n_s_per_m if mode == INFLATION else c.damping_deflation_n_s_per_m)
    bounds, ops = region_pressures(c.operating_points)
    x_bounds = [muscle.steady_state(p, float(np.interp(p, ps, springs))) for p in bounds]
    subsystems = []
    for j, p_op in enumerate(ops):
        s, d = float(np.interp(p_op, ps, springs)), float(np.interp(p_op, ps, dampings))
        x_op = muscle.steady_state(p_op, s)
        ratio = 1.0 - x_op / c.nominal_length_m
        q = s + p_op * muscle.area * 2.0 * muscle.a / c.nominal_length_m * ratio  # Eq. 9
        r = muscle.area * muscle.shape(x_op)  # N/Pa
        a = np.array([[0.0, 1.0], [-q / c.mass_kg, -d / c.mass_kg]])  # Eq. 13
        b = np.zeros((2, 2))  # inputs: P [kPa], 1 (the affine term)
        b[1, 0] = r * 1e3 / c.mass_kg
        b[1, 1] = (q * x_op - r * p_op) / c.mass_kg  # Eq. 12's f_j and -R P_op
        ad, bd = zero_order_hold(a, b, c.sample_time_s)  # Eq. 15
        subsystems.append(Subsystem(x_bounds[j], x_bounds[j + 1], x_op, p_op, s, d, ad, bd[:, 0], bd[:, 1]))
    return subsystems


def subsystem_of(subsystems: list[Subsystem], x: float) -> int:
    """Index of the subsystem whose guard holds x (the nearest end one outside the domain)."""
    for j, sub in enumerate(subsystems):
        if x < sub.x_high:
            return j
    return len(subsystems) - 1


def stage_weight(c: PwaSettings) -> np.ndarray:
    return np.diag(np.asarray(c.state_weight) + np.asarray(c.output_weight))


def _riccati(w: np.ndarray, sub: Subsystem, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """(T_j(W), K_j): one Riccati step of subsystem j and its LQR gain for the cost-to-go W."""
    b = sub.bd[:, None]
    k = np.linalg.solve(r + b.T @ w @ b, b.T @ w @ sub.ad)
    closed = sub.ad - b @ k
    return q + r * k.T @ k + closed.T @ w @ closed, k


def terminal_weight(c: PwaSettings, subsystems: list[Subsystem]) -> np.ndarray:
    """W: zero (`terminal: none`, the paper's printed W = 0) or `lqr_bound`.

    lqr_bound: a common upper bound of the LQR cost-to-go of every subsystem. Start from the
    largest DARE solution (alpha P_c >= P_j for all j), then raise W by the positive part of
    T_j(W) - W until T_j(W) <= W for every j (T_j the Riccati step of subsystem j with its own
    LQR gain K_j): W is then a common Lyapunov function of the switched terminal LQR
    u = -K_j (s - s_ref), the terminal-cost condition of MPC stability (Mayne et al. 2000),
    see `terminal_decrease_margin`.
    """
    if c.terminal == "none":
        return np.zeros((2, 2))
    q, r = stage_weight(c), c.input_weight
    ps = [solve_discrete_are(s.ad, s.bd[:, None], q, np.array([[r]])) for s in subsystems]
    centre = ps[len(ps) // 2]
    root = np.linalg.cholesky(np.linalg.inv(centre))
    w = max(float(np.max(np.linalg.eigvalsh(root.T @ p @ root))) for p in ps) * centre
    for _ in range(500):
        raise_by = np.zeros((2, 2))
        for sub in subsystems:
            values, vectors = np.linalg.eigh(_riccati(w, sub, q, r)[0] - w)
            raise_by += vectors @ np.diag(np.maximum(values, 0.0)) @ vectors.T
        if np.max(np.abs(raise_by)) <= 1e-12 * np.max(np.abs(w)):
            break
        w = w + 1.001 * raise_by
    return w


def terminal_decrease_margin(c: PwaSettings, subsystems: list[Subsystem]) -> float:
    """min_j lambda_min(W - T_j(W)) / lambda_max(W): >= 0 when W decreases along every subsystem's
    terminal LQR by at least the stage cost (terminal cost condition)."""
    w = terminal_weight(c, subsystems)
    if not np.any(w):
        return float("nan")
    q, r = stage_weight(c), c.input_weight
    worst = min(float(np.min(np.linalg.eigvalsh(w - _riccati(w, s, q, r)[0]))) for s in subsystems)
    return worst / float(np.max(np.linalg.eigvalsh(w)))


def parameter_polytope(c: PwaSettings, subsystems: list[Subsystem], j0: int) -> tuple[np.ndarray, np.ndarray]:
    """theta_a theta <= theta_b: x in subsystem j0's guard, |x'| <= the velocity bound, x_ref in the
    PWA domain, P_o and P_prev in 0..pressure_max."""
    lo = np.array([subsystems[j0].x_low, -c.velocity_bound_m_s, subsystems[0].x_low, 0.0, 0.0])
    hi = np.array(
        [subsystems[j0].x_high, c.velocity_bound_m_s, subsystems[-1].x_high, c.pressure_max_kpa, c.pressure_max_kpa]
    )
    eye = np.eye(5)
    return np.vstack([eye, -eye]), np.r_[hi, -lo]


def sequence_problem(
    c: PwaSettings, subsystems: list[Subsystem], sequence: tuple[int, ...], w_terminal: np.ndarray
) -> MpQp:
    """Condensed Eq. 17 for one switching sequence (j_0 .. j_(N-1)): decision dP (kPa), parameter theta."""
    m_theta, m_u, m_c = _predictions(c.horizon, subsystems, sequence)
    h, f, lin, y, yl, y0 = _condensed_cost(c, m_theta, m_u, m_c, w_terminal)
    g, w, s = _constraint_rows(c, subsystems, sequence, m_theta, m_u, m_c)
    theta_a, theta_b = parameter_polytope(c, subsystems, sequence[0])
    return MpQp(h, f, lin, y, yl, y0, g, w, s, theta_a, theta_b)


def _predictions(
    n: int, subsystems: list[Subsystem], sequence: tuple[int, ...]
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """(m_theta, m_u, m_c) with s_k = m_theta[k] theta + m_u[k] dP + m_c[k] for k = 0..N along the sequence."""
    n_t = 5
    m_theta = [np.zeros((2, n_t))]
    m_theta[0][0, 0], m_theta[0][1, 1] = 1.0, 1.0
    m_u, m_c = [np.zeros((2, n))], [np.zeros(2)]
    for k in range(n):
        sub = subsystems[sequence[k]]
        mt = sub.ad @ m_theta[k]
        mt[:, 3] += sub.bd  # P = P_o + dP
        mu = sub.ad @ m_u[k]
        mu[:, k] += sub.bd
        m_theta.append(mt)
        m_u.append(mu)
        m_c.append(sub.ad @ m_c[k] + sub.gd)
    return m_theta, m_u, m_c


def _condensed_cost(
    c: PwaSettings,
    m_theta: list[np.ndarray],
    m_u: list[np.ndarray],
    m_c: list[np.ndarray],
    w_terminal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """(H, F, c, Y, y, y0) of Eq. 17's cost written in dP and theta (the MpQp objective)."""
    n = c.horizon
    n_t = 5
    ref = np.zeros((2, n_t))
    ref[0, 2] = 1.0  # s_ref = [x_ref, 0]
    q_stage = stage_weight(c)
    h = 2.0 * c.input_weight * np.eye(n)
    f = np.zeros((n, n_t))
    lin = np.zeros(n)
    y = np.zeros((n_t, n_t))
    yl = np.zeros(n_t)
    y0 = 0.0
    for k in range(n + 1):
        weight = q_stage if k < n else w_terminal
        et, eu, ec = m_theta[k] - ref, m_u[k], m_c[k]
        h += 2.0 * eu.T @ weight @ eu
        f += 2.0 * eu.T @ weight @ et
        lin += 2.0 * eu.T @ weight @ ec
        y += 2.0 * et.T @ weight @ et
        yl += 2.0 * et.T @ weight @ ec
        y0 += float(ec @ weight @ ec)
    return h, f, lin, y, yl, y0


def _constraint_rows(
    c: PwaSettings,
    subsystems: list[Subsystem],
    sequence: tuple[int, ...],
    m_theta: list[np.ndarray],
    m_u: list[np.ndarray],
    m_c: list[np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, w, S) of G dP <= w + S theta: input bound, pressure range, slew, and the guard of every step."""
    n = c.horizon
    n_t = 5
    rows_g, rows_w, rows_s = [], [], []

    def add(g_row: np.ndarray, w_val: float, s_row: np.ndarray) -> None:
        rows_g.append(g_row)
        rows_w.append(w_val)
        rows_s.append(s_row)

    e_po, e_prev = np.eye(n_t)[3], np.eye(n_t)[4]
    slew = c.slew_kpa_per_s * c.sample_time_s
    for k in range(n):
        unit = np.eye(n)[k]
        add(unit, c.input_bound_kpa, np.zeros(n_t))
        add(-unit, c.input_bound_kpa, np.zeros(n_t))
        add(unit, c.pressure_max_kpa, -e_po)  # P_o + dP <= P_max
        add(-unit, 0.0, e_po)  # P_o + dP >= 0
        if k == 0:
            add(unit, slew, e_prev - e_po)  # P_o + dP_0 - P_prev <= slew Ts
            add(-unit, slew, e_po - e_prev)
        else:
            add(unit - np.eye(n)[k - 1], slew, np.zeros(n_t))
            add(np.eye(n)[k - 1] - unit, slew, np.zeros(n_t))
    for k in range(1, n + 1):
        low, high = (
            (subsystems[sequence[k]].x_low, subsystems[sequence[k]].x_high)
            if k < n
            else (subsystems[0].x_low, subsystems[-1].x_high)
        )
        add(m_u[k][0], high - m_c[k][0], -m_theta[k][0])  # x_k <= guard high
        add(-m_u[k][0], -low + m_c[k][0], m_theta[k][0])  # x_k >= guard low
    return np.array(rows_g), np.array(rows_w), np.array(rows_s)


def _feasible(problem: MpQp) -> bool:
    """Some (dP, theta) with theta in the parameter polytope meets every constraint (an LP)."""
    n_u, n_t = problem.n_u, problem.n_theta
    result = linprog(
        np.zeros(n_u + n_t),
        A_ub=np.vstack([np.c_[problem.g, -problem.s], np.c_[np.zeros((len(problem.theta_b), n_u)), problem.theta_a]]),
        b_ub=np.r_[problem.w, problem.theta_b],
        bounds=[(None, None)] * (n_u + n_t),
        method="highs",
    )
    return result.status == 0


def feasible_sequences(
    c: PwaSettings, subsystems: list[Subsystem], w_terminal: np.ndarray, j0: int
) -> list[tuple[tuple[int, ...], MpQp]]:
    """Switching sequences starting in j0 for which some parameter of the polytope has a feasible dP.

    Depth-first over prefixes: a prefix of length L is the horizon-L problem (a relaxation of
    every sequence extending it), so an infeasible prefix prunes all its extensions.
    """
    out = []
    stack: list[tuple[int, ...]] = [(j0,)]
    while stack:
        prefix = stack.pop()
        if len(prefix) == c.horizon:
            problem = sequence_problem(c, subsystems, prefix, w_terminal)
            if _feasible(problem):
                out.append((prefix, problem))
            continue
        if len(prefix) > 1 and not _feasible(
            sequence_problem(replace(c, horizon=len(prefix)), subsystems, prefix, w_terminal)
        ):
            continue
        stack.extend((*prefix, j) for j in reversed(range(len(subsystems))))
    return sorted(out, key=lambda item: item[0])


def slice_problem(problem: MpQp, x_ref: float, feedforward_kpa: float, previous_kpa: float) -> MpQp:
    """The problem on the [x, x'] plane at a fixed reference (the paper's 2-D partition, Fig. 10-11).

    theta = T [x, x'] + t with t = [0, 0, x_ref, P_o, P_prev]; the box rows on x and x' are kept.
    """
    t_map = np.zeros((5, 2))
    t_map[0, 0] = t_map[1, 1] = 1.0
    t0 = np.array([0.0, 0.0, x_ref, feedforward_kpa, previous_kpa])
    p = problem
    keep = np.any(p.theta_a[:, :2] != 0.0, axis=1)
    return MpQp(
        p.h,
        p.f @ t_map,
        p.c + p.f @ t0,
        t_map.T @ p.y @ t_map,
        t_map.T @ (p.y @ t0 + p.yl),
        float(p.y0 + p.yl @ t0 + 0.5 * t0 @ p.y @ t0),
        p.g,
        p.w + p.s @ t0,
        p.s @ t_map,
        p.theta_a[keep][:, :2],
        p.theta_b[keep],
    )


def unconstrained_gain_kpa_per_mm(c: PwaSettings, subsystems: list[Subsystem], input_weight: float) -> float:
    """First-move gain d(dP_0)/dx (kPa per mm) of the unconstrained Eq. 17 on the middle subsystem."""
    settings = replace(c, input_weight=input_weight)
    j = len(subsystems) // 2
    problem = sequence_problem(settings, subsystems, (j,) * c.horizon, terminal_weight(settings, subsystems))
    gain = -np.linalg.solve(problem.h, problem.f)
    return float(abs(gain[0, 0]) * 1e-3)


@dataclass
class PieceTable:
    """The explicit law of one (mode, j0): every region of every feasible sequence starting in j0.

    Regions of different sequences overlap; where several hold theta the one of least value
    (the sequence of least cost) gives the first move (Eq. 18 with the PWA CFTOC's min over sequences).
    """

    a: np.ndarray
    b: np.ndarray
    starts: np.ndarray
    gain: np.ndarray  # (R, 5): first move dP_0 = gain theta + offset
    offset: np.ndarray
    value_p: np.ndarray  # (R, 5, 5)
    value_q: np.ndarray
    value_r: np.ndarray
    sequence: np.ndarray  # (R,) index of the region's sequence
    a_t: np.ndarray = field(init=False, repr=False)  # a transposed, contiguous: theta @ a_t is 3x a @ theta

    def __post_init__(self) -> None:
        self.a_t = np.ascontiguousarray(self.a.T)

    @property
    def regions(self) -> int:
        return len(self.offset)

    def first_move(self, theta: np.ndarray, tol: float = 1e-8) -> float | None:
        """dP_0 (kPa), or None when theta is outside the explicit domain (no region holds it)."""
        if self.regions == 0:
            return None
        worst = np.maximum.reduceat(theta @ self.a_t - self.b, self.starts)
        inside = np.nonzero(worst <= tol)[0]
        if len(inside) == 0:
            return None
        if len(inside) > 1:
            values = (
                0.5 * np.einsum("i,rij,j->r", theta, self.value_p[inside], theta)
                + self.value_q[inside] @ theta
                + self.value_r[inside]
            )
            inside = inside[[int(np.argmin(values))]]
        i = int(inside[0])
        return float(self.gain[i] @ theta + self.offset[i])

    @staticmethod
    def stack(regions: list[tuple[int, Region]]) -> PieceTable:
        """From (sequence index, mpqp.Region) pairs."""
        if not regions:
            z = np.zeros((0, 5))
            return PieceTable(
                z,
                np.zeros(0),
                np.zeros(0, dtype=int),
                z,
                np.zeros(0),
                np.zeros((0, 5, 5)),
                z,
                np.zeros(0),
                np.zeros(0, dtype=int),
            )
        rs = [r for _, r in regions]
        return PieceTable(
            np.vstack([r.a for r in rs]),
            np.concatenate([r.b for r in rs]),
            np.cumsum([0] + [len(r.b) for r in rs])[:-1],
            np.stack([r.gain[0] for r in rs]),
            np.array([r.offset[0] for r in rs]),
            np.stack([r.value_p for r in rs]),
            np.stack([r.value_q for r in rs]),
            np.array([r.value_r for r in rs]),
            np.array([k for k, _ in regions]),
        )


class OnlinePwa:
    """The same PWA CFTOC solved at one parameter: a QP per feasible sequence (casadi conic), least cost wins."""

    def __init__(
        self, sequences: dict[tuple[int, int], list[tuple[tuple[int, ...], MpQp]]], solver: str = "daqp"
    ) -> None:
        import casadi

        self.sequences = sequences
        self.solvers: dict[tuple[int, int], list] = {}
        options: dict = {"print_time": False, "error_on_fail": False}
        if solver == "qpoases":
            options |= {"printLevel": "none"}
        if solver == "osqp":
            options |= {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True}}
        for key, items in sequences.items():
            self.solvers[key] = [
                casadi.conic("cftoc", solver, {"h": casadi.DM(p.h).sparsity(), "a": casadi.DM(p.g).sparsity()}, options)
                for _, p in items
            ]

    def solve(self, mode: int, j0: int, theta: np.ndarray) -> tuple[float, tuple[int, ...]] | None:
        """(dP_0 in kPa, the optimal sequence), or None when no sequence is feasible."""
        best: tuple[float, float, tuple[int, ...]] | None = None
        for (sequence, p), solver in zip(self.sequences[(mode, j0)], self.solvers[(mode, j0)], strict=True):
            result = solver(h=p.h, g=p.f @ theta + p.c, a=p.g, lba=-np.inf, uba=p.w + p.s @ theta)
            if not solver.stats()["success"]:
                continue
            u = np.asarray(result["x"]).ravel()
            if np.max(p.g @ u - p.w - p.s @ theta) > 1e-6:
                continue
            cost = p.objective(u, theta)
            if best is None or cost < best[0]:
                best = (cost, float(u[0]), sequence)
        return None if best is None else (best[1], best[2])


@dataclass
class BuildStats:
    """What the offline build of one mode saw (summed over j0 and sequences)."""

    sequences: int = 0
    regions: int = 0
    removed_rows: int = 0
    degenerate: int = 0
    exploration_gaps: int = 0
    qps_solved: int = 0
    seconds: float = 0.0


def all_sequences(c: PwaSettings) -> dict[tuple[int, int], list[tuple[tuple[int, ...], MpQp]]]:
    """Feasible switching sequences and their problems, per (mode, j0)."""
    out = {}
    for mode in (INFLATION, DEFLATION):
        subsystems = build_subsystems(c, mode)
        w_terminal = terminal_weight(c, subsystems)
        for j0 in range(len(subsystems)):
            out[(mode, j0)] = feasible_sequences(c, subsystems, w_terminal, j0)
    return out


def build_tables(
    c: PwaSettings, progress: Callable[[str], None] | None = None
) -> tuple[dict[tuple[int, int], PieceTable], dict[int, BuildStats]]:
    """The explicit PWA CFTOC: an mpQP per feasible sequence, stacked per (mode, j0)."""
    tables, stats = {}, {INFLATION: BuildStats(), DEFLATION: BuildStats()}
    for (mode, j0), items in all_sequences(c).items():
        started = time.perf_counter()
        regions = []
        st = stats[mode]
        for k, (_, problem) in enumerate(items):
            solution = solve_mpqp(problem)
            regions += [(k, r) for r in solution.regions]
            st.removed_rows += solution.removed_rows
            st.degenerate += solution.degenerate
            st.exploration_gaps += len(solution.gaps)
            st.qps_solved += solution.qps_solved
        st.sequences += len(items)
        st.regions += len(regions)
        tables[(mode, j0)] = PieceTable.stack(regions)
        st.seconds += time.perf_counter() - started
        if progress is not None:
            progress(
                f"mode {mode:+d} j0 {j0}: {len(items)} sequences, {len(regions)} regions, "
                f"{time.perf_counter() - started:.0f} s"
            )
    return tables, stats


def sample_parameter(c: PwaSettings, subsystems: list[Subsystem], j0: int, rng: np.random.Generator) -> np.ndarray:
    """A random theta the law can meet: x in j0's guard, |x'| <= the bound, x_ref in the domain,
    P_o from Eq. 5 with S_j0, P_prev within the slew step of P_o (clipped to 0..P_max)."""
    muscle = Muscle(c)
    x = rng.uniform(subsystems[j0].x_low, subsystems[j0].x_high)
    x_ref = rng.uniform(subsystems[0].x_low, subsystems[-1].x_high)
    feedforward = muscle.feedforward_pa(x_ref, subsystems[j0].spring) / 1e3
    slew = c.slew_kpa_per_s * c.sample_time_s
    previous = float(np.clip(feedforward + rng.uniform(-slew, slew), 0.0, c.pressure_max_kpa))
    return np.array([x, rng.uniform(-c.velocity_bound_m_s, c.velocity_bound_m_s), x_ref, feedforward, previous])
