"""Feedforward + constrained finite-time optimal control on a PWA PAM model: CFTOC paper (law `cftoc`).

| CFTOC paper | here |
|---|---|
| Eq. 5: P_o = (S x + F_L) / (pi r0^2 [a (1 - x/l0)^2 - b]) | `feedforward_pa`, with S of the active region and mode |
| Eq. 9-13: M x'' + D x' + Q x = Q x_op + R dP, A_j, B_j | `Subsystem`, one per region j and mode |
| Eq. 15: ZOH at Ts | `expm` of the augmented matrix |
| Eq. 17: cost with V = Vy = 1e6 I, U = 1e-4, W = 0, N = 3 | `qp_matrices` |
| Eq. 18: dP = F_j x + G_j on polyhedra | `pam_control.mpqp` (explicit) or casadi daqp/qpOASES (online) |
| Eq. 19: Schmitt trigger on x', g = 0.03 m/s | `SchmittTrigger` |

Interpretations (the text leaves them open):
- Eq. 17 is taken in deviation coordinates about the reference, x~ = [x - x_ref, x'] with dP in
  kPa; read in absolute coordinates V would pull the muscle back to x = 0.
- The region j (the one holding the measured x) and the mode are held over the horizon: a
  QP per (j, mode), not the MIQP of a PWA horizon; the affine offset between region j's
  equilibrium and (x_ref, P_o) is dropped, so the parameter of each QP is theta = x~ in R^2.
- Constraints: |dP| <= 100 kPa (paper), |x - x_ref| <= `error_band_m` and |x'| <=
  `velocity_band_m_s` on the predicted states; W = 0 and no terminal set (the paper's
  terminal-set remark is not reproduced), so stability is checked by simulation.
- Mode: Eq. 19 on the velocity estimate; in addition a reference farther than
  `reference_mode_band_m` from x sets the mode by its direction ("depending on the operating
  state that the reference signal imposes"): slow moves never reach g = 0.03 m/s here.
- Weights: V and Vy are diagonal on [x - x_ref, x']; with the paper's 1e6 on the velocity
  too, the short horizon (W = 0) trades the approach for a slow muscle and the braid
  friction stops it centimetres short (measured: 10.7 % error at 0.06 m); the rig YAML's
  default uses 1e4 on the velocity and reports the paper's weights beside it.
- Regions: E = 6 spans 0-100 kPa, 100-200, ..., 500-600 (linearised at 50, 150, .., 550 kPa);
  E = 11 spans 0-100 kPa, then 50 kPa steps (linearised at 50 and 125, 175, .., 575 kPa);
  boundaries are the open-loop steady states of those pressures under the mode's S(P).
The explicit table is cached under `cache_dir` keyed by a hash of the block; `pam-cftoc-build`
(`python -m pam_tools.build_cftoc`) builds it ahead of time.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from pam_control.mpqp import ExplicitSolution, Region, solve_mpqp
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference

INFLATION, DEFLATION = 1, -1
CACHE_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class CftocConfig:
    """A `controllers.<name>` block with `law: cftoc`: the law's own PAM model and the CFTOC settings."""

    law: str = param("cftoc")
    solver: str = param("explicit (mpQP table) or online (QP each step)", default="explicit",
                        choices=("explicit", "online"))
    online_solver: str = param("casadi conic plugin of the online path", default="daqp",
                               choices=("daqp", "qpoases", "osqp"))
    operating_points: int = param("E: 6 or 11 PWA subsystems per mode", default=6)
    horizon: int = param("N", default=3, ge=1, le=8)
    sample_time_s: float = param("s; Ts of the CFTOC (paper: 0.1)", default=0.1, gt=0.0)
    state_weight: tuple[float, ...] = param("diag V on [x - x_ref, x'] (paper: 1e6 I)", default=[1e6, 1e6])
    output_weight: tuple[float, ...] = param("diag Vy on y = C x~ (paper: 1e6 I, C = I)", default=[1e6, 1e6])
    input_weight: float = param("U, per kPa^2", default=1e-4, gt=0.0)
    terminal_weight: float = param("W (times I)", default=0.0, ge=0.0)
    input_bound_kpa: float = param("kPa; |dP| bound", default=100.0, gt=0.0)
    error_band_m: float = param("m; |x - x_ref| bound on the predicted states", default=0.1, gt=0.0)
    velocity_band_m_s: float = param("m/s; |x'| bound on the predicted states", default=1.0, gt=0.0)
    schmitt_threshold_m_s: float = param("m/s; g of Eq. 19", default=0.03, gt=0.0)
    reference_mode_band_m: float = param(
        "m; a reference farther than this from x sets the mode by its direction (0 = Eq. 19 alone)",
        default=0.002, ge=0.0)
    nominal_length_m: float = param("m; l0")
    initial_radius_m: float = param("m; r0")
    initial_braid_angle_rad: float = param("rad; theta0")
    mass_kg: float = param("kg; M")
    load_force_n: float = param("N; F_L")
    table_pressure_pa: tuple[float, ...] = param("Pa; where the identified S, D are tabulated")
    spring_inflation_n_per_m: tuple[float, ...] = param("N/m; S(P), inflation (Eq. 22)")
    damping_inflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P), inflation (Eq. 23)")
    spring_deflation_n_per_m: tuple[float, ...] = param("N/m; S(P), deflation")
    damping_deflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P), deflation")
    cache_dir: str = param("where explicit tables are cached", default="~/.cache/pam_rigs/cftoc")

    def validate(self, prefix: str) -> None:
        for name in ("state_weight", "output_weight"):
            if len(getattr(self, name)) != 2 or min(getattr(self, name)) < 0.0:
                raise ConfigError(f"{prefix}.{name}", "needs 2 entries >= 0 (position, velocity)")
        if self.operating_points not in (6, 11):
            raise ConfigError(f"{prefix}.operating_points", "must be 6 or 11 (the paper's E)")
        n = len(self.table_pressure_pa)
        for name in ("spring_inflation_n_per_m", "damping_inflation_n_s_per_m", "spring_deflation_n_per_m",
                     "damping_deflation_n_s_per_m"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"{prefix}.{name}", "needs one value per table_pressure_pa entry")

    def digest(self) -> str:
        """Hash of everything the explicit table depends on."""
        settings = {k: v for k, v in asdict(self).items() if k not in ("solver", "online_solver", "cache_dir")}
        settings["cache_version"] = CACHE_VERSION
        return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:20]


@dataclass
class Subsystem:
    """One PWA piece (CFTOC paper Eq. 12-15) for x in [x_low, x_high) and one mode."""

    x_low: float
    x_high: float
    x_op: float
    p_op_pa: float
    spring: float
    damping: float
    ad: np.ndarray
    bd: np.ndarray  # per kPa


class Muscle:
    """The law's Eq. 1 and Eq. 5."""

    def __init__(self, c: CftocConfig) -> None:
        self.c = c
        self.area = math.pi * c.initial_radius_m**2
        self.a = 3.0 / math.tan(c.initial_braid_angle_rad) ** 2
        self.b = 1.0 / math.sin(c.initial_braid_angle_rad) ** 2

    def shape(self, x: float) -> float:
        return self.a * (1.0 - x / self.c.nominal_length_m) ** 2 - self.b

    def feedforward_pa(self, x: float, spring: float) -> float:
        """CFTOC paper Eq. 5."""
        return (spring * x + self.c.load_force_n) / (self.area * self.shape(x))

    def steady_state(self, pressure_pa: float, spring: float) -> float:
        """x solving Eq. 5 for a pressure (an open-loop steady state)."""
        if pressure_pa <= 0.0:
            return -self.c.load_force_n / spring
        return float(brentq(lambda x: self.area * pressure_pa * self.shape(x) - spring * x - self.c.load_force_n,
                            -0.05, self.c.nominal_length_m * 0.5))


def region_pressures(operating_points: int) -> tuple[list[float], list[float]]:
    """(boundary pressures, linearisation pressures) in Pa, as Section IV-B describes."""
    if operating_points == 6:
        return [0.0, *np.arange(1e5, 6e5 + 1, 1e5)], list(np.arange(0.5e5, 5.6e5, 1e5))
    return [0.0, *np.arange(1e5, 6e5 + 1, 0.5e5)], [0.5e5, *np.arange(1.25e5, 5.8e5, 0.5e5)]


def build_subsystems(c: CftocConfig, mode: int) -> list[Subsystem]:
    """The E subsystems of one mode, discretised at Ts."""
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
        r = muscle.area * muscle.shape(x_op)
        a = np.array([[0.0, 1.0], [-q / c.mass_kg, -d / c.mass_kg]])  # Eq. 13
        b = np.array([[0.0], [r / c.mass_kg * 1e3]])  # per kPa
        block = np.zeros((3, 3))
        block[:2, :2], block[:2, 2:] = a, b
        phi = expm(block * c.sample_time_s)  # Eq. 15, zero-order hold
        subsystems.append(Subsystem(x_bounds[j], x_bounds[j + 1], x_op, p_op, s, d, phi[:2, :2], phi[:2, 2:]))
    return subsystems


def qp_matrices(c: CftocConfig, sub: Subsystem) -> tuple[np.ndarray, ...]:
    """Condensed Eq. 17: (H, F, G, w, S) of min 1/2 U'HU + theta'F'U s.t. G U <= w + S theta."""
    n = c.horizon
    phi = [np.linalg.matrix_power(sub.ad, i) for i in range(n + 1)]
    gamma = np.zeros((2 * n, n))
    for i in range(1, n + 1):  # x_i = A^i theta + sum_k A^(i-1-k) B u_k
        for k in range(i):
            gamma[2 * (i - 1):2 * i, k] = (phi[i - 1 - k] @ sub.bd)[:, 0]
    big_phi = np.vstack(phi[1:])
    stage = np.diag(np.asarray(c.state_weight) + np.asarray(c.output_weight))
    q_bar = np.kron(np.diag([1.0] * (n - 1) + [0.0]), stage) + np.kron(np.diag([0.0] * (n - 1) + [1.0]),
                                                                       c.terminal_weight * np.eye(2))
    h = 2.0 * (gamma.T @ q_bar @ gamma + c.input_weight * np.eye(n))
    f = 2.0 * gamma.T @ q_bar @ big_phi
    eye = np.eye(n)
    rows_g = [eye, -eye]
    rows_w = [np.full(n, c.input_bound_kpa), np.full(n, c.input_bound_kpa)]
    rows_s = [np.zeros((n, 2)), np.zeros((n, 2))]
    for component, band in ((0, c.error_band_m), (1, c.velocity_band_m_s)):
        pick = gamma[component::2]
        phi_c = big_phi[component::2]
        rows_g += [pick, -pick]
        rows_w += [np.full(n, band), np.full(n, band)]
        rows_s += [-phi_c, phi_c]
    return h, f, np.vstack(rows_g), np.concatenate(rows_w), np.vstack(rows_s)


def theta_box(c: CftocConfig) -> tuple[np.ndarray, np.ndarray]:
    bound = np.array([c.error_band_m, c.velocity_band_m_s])
    return -bound, bound


def build_explicit(c: CftocConfig) -> dict[int, list[ExplicitSolution]]:
    """mpQP of every (mode, region): the offline part."""
    tables = {}
    for mode in (INFLATION, DEFLATION):
        tables[mode] = [solve_mpqp(*qp_matrices(c, sub), theta_box(c)) for sub in build_subsystems(c, mode)]
    return tables


def _cache_path(c: CftocConfig) -> Path:
    return Path(os.path.expanduser(c.cache_dir)) / f"cftoc_{c.digest()}.npz"


def save_explicit(tables: dict[int, list[ExplicitSolution]], path: Path) -> None:
    arrays: dict[str, np.ndarray] = {}
    for mode, solutions in tables.items():
        for j, solution in enumerate(solutions):
            for k, region in enumerate(solution.regions):
                key = f"{mode}_{j}_{k}"
                arrays[f"{key}_a"], arrays[f"{key}_b"] = region.a, region.b
                arrays[f"{key}_gain"], arrays[f"{key}_offset"] = region.gain, region.offset
                arrays[f"{key}_active"] = np.asarray(region.active, dtype=int)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def load_explicit(path: Path, regions_per_mode: int) -> dict[int, list[ExplicitSolution]]:
    data = np.load(path)
    tables: dict[int, list[ExplicitSolution]] = {}
    for mode in (INFLATION, DEFLATION):
        tables[mode] = []
        for j in range(regions_per_mode):
            regions, k = [], 0
            while f"{mode}_{j}_{k}_a" in data:
                key = f"{mode}_{j}_{k}"
                regions.append(Region(data[f"{key}_a"], data[f"{key}_b"], data[f"{key}_gain"],
                                      data[f"{key}_offset"], tuple(data[f"{key}_active"].tolist())))
                k += 1
            tables[mode].append(ExplicitSolution(regions))
    return tables


def explicit_tables(c: CftocConfig) -> tuple[dict[int, list[ExplicitSolution]], bool]:
    """(tables, built_now): load the cached artefact, or build and cache it (configure time only)."""
    path = _cache_path(c)
    if path.exists():
        return load_explicit(path, c.operating_points), False
    tables = build_explicit(c)
    save_explicit(tables, path)
    return tables, True


class SchmittTrigger:
    """CFTOC paper Eq. 19: r(k) = 1 if x' >= g, -1 if x' <= -g, else r(k - 1)."""

    def __init__(self, threshold: float, initial: int = INFLATION) -> None:
        self.threshold = threshold
        self.mode = initial

    def __call__(self, velocity: float) -> int:
        if velocity >= self.threshold:
            self.mode = INFLATION
        elif velocity <= -self.threshold:
            self.mode = DEFLATION
        return self.mode


class OnlineQp:
    """The same QPs solved each step with a casadi conic solver, warm-started."""

    def __init__(self, c: CftocConfig, matrices: dict[tuple[int, int], tuple[np.ndarray, ...]]) -> None:
        import casadi

        self.casadi = casadi
        self.matrices = matrices
        self.solvers = {}
        self.warm: dict[tuple[int, int], Any] = {}
        for key, (h, _, g, _, _) in matrices.items():
            options: dict[str, Any] = {"print_time": False}
            if c.online_solver == "qpoases":
                options |= {"printLevel": "none"}
            if c.online_solver == "osqp":
                options |= {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True}}
            self.solvers[key] = casadi.conic("cftoc", c.online_solver, {"h": casadi.DM(h).sparsity(),
                                                                        "a": casadi.DM(g).sparsity()}, options)

    def first_input(self, key: tuple[int, int], theta: np.ndarray) -> float:
        h, f, g, w, s = self.matrices[key]
        args: dict[str, Any] = {"h": h, "g": f @ theta, "a": g, "lba": -np.inf, "uba": w + s @ theta}
        if key in self.warm:
            args["x0"], args["lam_a0"] = self.warm[key]
        result = self.solvers[key](**args)
        self.warm[key] = (result["x"], result["lam_a"])
        return float(result["x"][0])


class Cftoc:
    """Feedforward (Eq. 5) + CFTOC (Eq. 17-18) with the Schmitt-triggered mode (Eq. 19)."""

    def __init__(self, config: CftocConfig, period_s: float, pressure_limits_pa: tuple[float, float]) -> None:
        self.config = config
        self.muscle = Muscle(config)
        self.subsystems = {mode: build_subsystems(config, mode) for mode in (INFLATION, DEFLATION)}
        self.decimation = max(round(config.sample_time_s / period_s), 1)
        self.trigger = SchmittTrigger(config.schmitt_threshold_m_s)
        self.limits = pressure_limits_pa
        self.explicit: dict[int, list[ExplicitSolution]] | None = None
        self.online: OnlineQp | None = None
        self.built_now = False
        if config.solver == "explicit":
            self.explicit, self.built_now = explicit_tables(config)
        else:
            self.online = OnlineQp(config, {(mode, j): qp_matrices(config, sub)
                                            for mode, subs in self.subsystems.items() for j, sub in enumerate(subs)})
        self.tick = 0
        self.held = np.zeros(1)
        self.last = {"mode": INFLATION, "region": 0, "feedforward_pa": 0.0, "delta_kpa": 0.0}

    def region_of(self, mode: int, x: float) -> int:
        subs = self.subsystems[mode]
        for j, sub in enumerate(subs):
            if x < sub.x_high:
                return j
        return len(subs) - 1

    def delta_kpa(self, mode: int, region: int, theta: np.ndarray) -> float:
        if self.explicit is not None:
            return self.explicit[mode][region].first_input(theta)
        assert self.online is not None
        return self.online.first_input((mode, region), theta)

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Start a new sample at once; the optimal control has no integrator to initialise."""
        self.tick = 0
        self.held = np.asarray(applied_pa, dtype=float).copy()

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        if self.tick % self.decimation == 0:
            x, v = float(measurement.position[0]), float(measurement.velocity[0])
            x_ref = float(reference.position[0])
            mode = self.trigger(v)
            band = self.config.reference_mode_band_m
            if band > 0.0 and abs(x_ref - x) > band:  # "the operating state that the reference imposes"
                mode = self.trigger.mode = INFLATION if x_ref > x else DEFLATION
            region = self.region_of(mode, x)
            spring = self.subsystems[mode][self.region_of(mode, x_ref)].spring
            feedforward = self.muscle.feedforward_pa(x_ref, spring)
            delta = self.delta_kpa(mode, region, np.array([x - x_ref, v]))
            pressure = min(max(feedforward + 1e3 * delta, self.limits[0]), self.limits[1])
            self.held = np.array([pressure])
            self.last = {"mode": mode, "region": region, "feedforward_pa": feedforward, "delta_kpa": delta}
        self.tick += 1
        return self.held.copy()

    def report(self) -> dict[str, str]:
        counts = {m: [len(s.regions) for s in tables] for m, tables in (self.explicit or {}).items()}
        return {"solver": self.config.solver, "mode": str(self.last["mode"]), "region": str(self.last["region"]),
                "regions_inflation": str(sum(counts.get(INFLATION, []))),
                "regions_deflation": str(sum(counts.get(DEFLATION, [])))}


def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> Cftoc:
    """Entry point: one chamber, a contraction output."""
    if len(rig.chambers) != 1:
        raise ConfigError(f"{prefix}.law", f"cftoc drives one muscle; rig '{rig.name}' has {len(rig.chambers)}")
    config = load_section(CftocConfig, block, prefix)
    return Cftoc(config, rig.timing.period_s, (rig.limits.pressure_min_pa, rig.limits.pressure_max_pa))
