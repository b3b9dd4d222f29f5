"""Feedforward + constrained finite-time optimal control on the PWA PAM model: CFTOC paper (law `cftoc`).

| CFTOC paper | here |
|---|---|
| Eq. 5: P_o = (S x_ref + F_L) / (pi r0^2 [a (1 - x_ref/l0)^2 - b]) | `Muscle.feedforward_pa`, S of x's subsystem |
| Eq. 9-15: PWA subsystems with their affine terms, ZOH at Ts | `pam_control.design.pwa_cftoc.build_subsystems` |
| Eq. 16: guards (x intervals) select the subsystem of every predicted step | `sequence_problem`, a QP per sequence |
| Eq. 17: V = Vy = 1e6 I, U = 1e-4 (exponent sign read), N = 3; W: LQR bound | `sequence_problem`, `terminal_weight` |
| Eq. 18: dP = F_j theta + G_j on polyhedra | `pam_control.design.mpqp` (explicit, cached); online a QP per sequence |
| Eq. 19: Schmitt trigger on x', g = 0.03 m/s | `SchmittTrigger` |

The problem, its constraints (|dP| <= 100 kPa, 0-6 bar, the rig's slew against the previous
command) and the readings of the text are in `pam_control.design.pwa_cftoc`'s docstring. The parameter
is theta = [x, x', x_ref, P_o, P_prev]: one table serves every reference. A parameter outside the
explicit domain (no region holds it, e.g. |x'| above `velocity_bound_m_s` or x outside the PWA
domain) is solved online (same problem) and counted (`outside_domain`); when no sequence is
feasible (e.g. a previous command more than slew + 100 kPa from P_o) the command moves towards
P_o by the slew limit and is counted (`infeasible`).
Mode: Eq. 19 on the velocity estimate; in addition a reference farther than
`reference_mode_band_m` from x sets the mode by its direction ("depending on the operating
state that the reference signal imposes"): slow moves never reach g = 0.03 m/s here.
The explicit table is cached under `cache_dir` keyed by a hash of the block and CACHE_VERSION;
`python -m pam_tools.calibrate.build_cftoc` builds it ahead of time.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from pam_control.design.pwa_cftoc import (
    DEFLATION,
    INFLATION,
    Muscle,
    OnlinePwa,
    PieceTable,
    PwaSettings,
    all_sequences,
    build_subsystems,
    build_tables,
    subsystem_of,
)
from pam_control.laws import control_law
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import Limits, RigConfig, check_braid_angle
from pam_interfaces.signals import Measurement, Reference

__all__ = ["DEFLATION", "INFLATION", "Cftoc", "CftocConfig", "SchmittTrigger", "build", "explicit_tables"]

# The block's muscle geometry, compared with plant.params of the same names unless `model_mismatch`.
NOMINAL_GEOMETRY = ("nominal_length_m", "initial_radius_m", "initial_braid_angle_rad")

CACHE_VERSION = 2  # of the cached table's layout: the PWA CFTOC of pwa_cftoc (1 was one LTI QP per region)


@dataclass(frozen=True, kw_only=True)
class CftocConfig:
    """A `controllers.<name>` block with `law: cftoc`: the law's own PAM model and the CFTOC settings."""

    law: str = param("cftoc")
    solver: str = param(
        "explicit (mpQP table) or online (a QP per switching sequence each step)",
        default="explicit",
        choices=("explicit", "online"),
    )
    online_solver: str = param(
        "casadi conic plugin of the online path and the fallback", default="daqp", choices=("daqp", "qpoases", "osqp")
    )
    operating_points: int = param("E: 6 or 11 PWA subsystems per mode", default=6)
    horizon: int = param("N", default=3, ge=1, le=5)
    sample_time_s: float = param("s; Ts of the CFTOC (paper: 0.1)", default=0.1, gt=0.0)
    state_weight: tuple[float, ...] = param("diag V on [x - x_ref, x'] (paper: 1e6 I)", default=[1e6, 1e6])
    output_weight: tuple[float, ...] = param("diag Vy on y - y_ref, y = C s, C = I (paper: 1e6 I)", default=[1e6, 1e6])
    input_weight: float = param("U, per kPa^2 (paper: 10^-4, the exponent's sign read)", default=1e-4, gt=0.0)
    terminal: str = param(
        "terminal weight W: lqr_bound (common LQR cost-to-go bound) or none (W = 0)",
        default="lqr_bound",
        choices=("lqr_bound", "none"),
    )
    input_bound_kpa: float = param("kPa; |dP| bound (paper: 100)", default=100.0, gt=0.0)
    velocity_bound_m_s: float = param("m/s; |x'| of the explicit domain (not a constraint)", default=0.3, gt=0.0)
    schmitt_threshold_m_s: float = param("m/s; g of Eq. 19", default=0.03, gt=0.0)
    reference_mode_band_m: float = param(
        "m; a reference farther than this from x sets the mode by its direction (0 = Eq. 19 alone)",
        default=0.002,
        ge=0.0,
    )
    nominal_length_m: float = param("m; l0", gt=0.0)
    initial_radius_m: float = param("m; r0", gt=0.0)
    initial_braid_angle_rad: float = param("rad; theta0, below the neutral angle 54.7 deg (0.9553 rad)", gt=0.0)
    model_mismatch: bool = param(
        "true: the muscle above (NOMINAL_GEOMETRY) differs from plant.params on purpose (a law designed on "
        "another muscle); false: each must equal the plant's",
        default=False,
    )
    mass_kg: float = param("kg; M", gt=0.0)
    load_force_n: float = param("N; F_L", ge=0.0)
    table_pressure_pa: tuple[float, ...] = param("Pa; where the identified S, D are tabulated")
    spring_inflation_n_per_m: tuple[float, ...] = param("N/m; S(P), inflation (Eq. 22)")
    damping_inflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P), inflation (Eq. 23)")
    spring_deflation_n_per_m: tuple[float, ...] = param("N/m; S(P), deflation")
    damping_deflation_n_s_per_m: tuple[float, ...] = param("N s/m; D(P), deflation")
    cache_dir: str = param("where explicit tables are cached", default="~/.cache/pam_rigs/cftoc")

    def validate(self, prefix: str) -> None:
        check_braid_angle(f"{prefix}.initial_braid_angle_rad", self.initial_braid_angle_rad)
        for name in ("state_weight", "output_weight"):
            if len(getattr(self, name)) != 2 or min(getattr(self, name)) < 0.0:
                raise ConfigError(f"{prefix}.{name}", "needs 2 entries >= 0 (position, velocity)")
        if self.operating_points not in (6, 11):
            raise ConfigError(f"{prefix}.operating_points", "must be 6 or 11 (the paper's E)")
        n = len(self.table_pressure_pa)
        for name in (
            "spring_inflation_n_per_m",
            "damping_inflation_n_s_per_m",
            "spring_deflation_n_per_m",
            "damping_deflation_n_s_per_m",
        ):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"{prefix}.{name}", "needs one value per table_pressure_pa entry")
            if any(v <= 0.0 for v in getattr(self, name)):
                raise ConfigError(f"{prefix}.{name}", "must be positive everywhere (unphysical otherwise)")


def pwa_settings(c: CftocConfig, pressure_max_pa: float, slew_pa_per_s: float) -> PwaSettings:
    """The problem's settings: the block's plus the rig's pressure range and slew."""
    names = {f.name for f in fields(PwaSettings)}
    values = {k: v for k, v in asdict(c).items() if k in names}
    return PwaSettings(**values, pressure_max_kpa=pressure_max_pa / 1e3, slew_kpa_per_s=slew_pa_per_s / 1e3)


def digest(settings: PwaSettings) -> str:
    """Hash of everything the explicit table depends on, with the format version."""
    data = asdict(settings) | {"cache_version": CACHE_VERSION}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


_FIELDS = ("a", "b", "starts", "gain", "offset", "value_p", "value_q", "value_r", "sequence")


def save_tables(tables: dict[tuple[int, int], PieceTable], path: Path) -> None:
    arrays = {f"{mode}_{j0}_{name}": getattr(t, name) for (mode, j0), t in tables.items() for name in _FIELDS}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def load_tables(path: Path, operating_points: int) -> dict[tuple[int, int], PieceTable]:
    """The cached table; a file that is not one (truncated, foreign, of another layout) is one ConfigError."""
    try:
        with np.load(path) as data:
            return {
                (mode, j0): PieceTable(*(np.array(data[f"{mode}_{j0}_{name}"]) for name in _FIELDS))
                for mode in (INFLATION, DEFLATION)
                for j0 in range(operating_points)
            }
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise ConfigError(
            "cache_dir",
            f"cached CFTOC table {path} is unreadable ({type(err).__name__}: "
            f"{' '.join(str(err).split())[:120]}); delete it to rebuild "
            "(python -m pam_tools.calibrate.build_cftoc)",
        ) from None


def cache_path(settings: PwaSettings, cache_dir: str) -> Path:
    return Path(os.path.expanduser(cache_dir)) / f"cftoc_{digest(settings)}.npz"


def explicit_tables(
    settings: PwaSettings, cache_dir: str, progress: Callable[[str], None] | None = None
) -> tuple[dict[tuple[int, int], PieceTable], bool]:
    """(tables, built_now): load the cached artefact, or build and cache it (configure time only).

    The build statistics go next to it as JSON (`build_stats`)."""
    path = cache_path(settings, cache_dir)
    if path.exists():
        return load_tables(path, settings.operating_points), False
    tables, stats = build_tables(settings, progress)
    save_tables(tables, path)
    path.with_suffix(".json").write_text(json.dumps({str(m): asdict(s) for m, s in stats.items()}))
    return tables, True


def build_stats(settings: PwaSettings, cache_dir: str) -> dict[str, dict[str, float]]:
    """The statistics saved by the build of this table ({} if built by an older version)."""
    path = cache_path(settings, cache_dir).with_suffix(".json")
    return json.loads(path.read_text()) if path.exists() else {}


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


class Cftoc:
    """Feedforward (Eq. 5) + PWA CFTOC (Eq. 17-18) with the Schmitt-triggered mode (Eq. 19)."""

    def __init__(
        self, config: CftocConfig, period_s: float, pressure_limits_pa: tuple[float, float], slew_pa_per_s: float
    ) -> None:
        self.config = config
        self.settings = pwa_settings(config, pressure_limits_pa[1], slew_pa_per_s)
        self.muscle = Muscle(self.settings)
        self.subsystems = {mode: build_subsystems(self.settings, mode) for mode in (INFLATION, DEFLATION)}
        self.decimation = max(round(config.sample_time_s / period_s), 1)
        self.trigger = SchmittTrigger(config.schmitt_threshold_m_s)
        self.limits = pressure_limits_pa
        self.slew_step_pa = slew_pa_per_s * config.sample_time_s
        self.explicit: dict[tuple[int, int], PieceTable] | None = None
        self._online: OnlinePwa | None = None
        self.built_now = False
        if config.solver == "explicit":
            self.explicit, self.built_now = explicit_tables(self.settings, config.cache_dir)
        _ = self.online  # also the explicit law's fallback: built now, not at its first use in the loop
        self.tick = 0
        self.held = np.zeros(1)
        self.counts = {"explicit": 0, "online": 0, "outside_domain": 0, "infeasible": 0}
        self.last = {"mode": INFLATION, "region": 0, "feedforward_pa": 0.0, "delta_kpa": 0.0}

    @property
    def online(self) -> OnlinePwa:
        """The online solver: the online law, and the explicit law outside its domain."""
        if self._online is None:
            self._online = OnlinePwa(all_sequences(self.settings), self.config.online_solver)
        return self._online

    def parameter(self, x: float, v: float, x_ref: float, mode: int) -> tuple[int, float, np.ndarray]:
        """(j0, P_o in Pa, theta): the subsystem of the current state and Eq. 5 with its S."""
        j0 = subsystem_of(self.subsystems[mode], x)
        feedforward = self.muscle.feedforward_pa(x_ref, self.subsystems[mode][j0].spring)
        return j0, feedforward, np.array([x, v, x_ref, feedforward / 1e3, float(self.held[0]) / 1e3])

    def first_move_kpa(self, mode: int, j0: int, theta: np.ndarray) -> float | None:
        """dP_0: explicit table, else online (counted); None when the problem is infeasible."""
        if self.explicit is not None:
            delta = self.explicit[(mode, j0)].first_move(theta)
            if delta is not None:
                self.counts["explicit"] += 1
                return delta
            self.counts["outside_domain"] += 1
        solved = self.online.solve(mode, j0, theta)
        if solved is None:
            return None
        self.counts["online"] += 1
        return solved[0]

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Start a new sample at once from the applied pressure (the slew constraint's P_prev)."""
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
            j0, feedforward, theta = self.parameter(x, v, x_ref, mode)
            delta = self.first_move_kpa(mode, j0, theta)
            if delta is None:  # no feasible sequence: towards P_o at the slew limit
                self.counts["infeasible"] += 1
                previous = float(self.held[0])
                target = min(max(feedforward, previous - self.slew_step_pa), previous + self.slew_step_pa)
                delta = (target - feedforward) / 1e3
            # the constraints hold 0..P_max already; this clip only absorbs solver round-off (< 1e-6 kPa)
            pressure = min(max(feedforward + 1e3 * delta, self.limits[0]), self.limits[1])
            self.held = np.array([pressure])
            self.last = {"mode": mode, "region": j0, "feedforward_pa": feedforward, "delta_kpa": delta}
        self.tick += 1
        return self.held.copy()

    def report(self) -> dict[str, str]:
        regions = {
            m: sum(t.regions for (mode, _), t in (self.explicit or {}).items() if mode == m)
            for m in (INFLATION, DEFLATION)
        }
        return {
            "solver": self.config.solver,
            "mode": str(self.last["mode"]),
            "subsystem": str(self.last["region"]),
            "regions_inflation": str(regions[INFLATION]),
            "regions_deflation": str(regions[DEFLATION]),
            **{k: str(v) for k, v in self.counts.items()},
        }


@control_law("cftoc", "feedforward + constrained finite-time optimal control on a PWA model (CFTOC paper)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> Cftoc:
    """Entry point: one chamber, a contraction output."""
    if len(rig.chambers) != 1:
        raise ConfigError(f"{prefix}.law", f"cftoc drives one muscle; rig '{rig.name}' has {len(rig.chambers)}")
    config = load_section(CftocConfig, block, prefix)
    if not config.model_mismatch:
        check_same_muscle(config, parameters, prefix)
    check_liftable(config, rig.limits, prefix)
    return Cftoc(
        config,
        rig.timing.period_s,
        (rig.limits.pressure_min_pa, rig.limits.pressure_max_pa),
        rig.limits.pressure_slew_pa_per_s,
    )


def check_liftable(config: CftocConfig, limits: Limits, prefix: str) -> None:
    """The block's load below what its muscle pulls at the rig's highest pressure and no contraction
    (CFTOC paper Eq. 1 at x = 0, its largest force): else no pressure holds the load (Eq. 5 has no root)."""
    muscle = Muscle(pwa_settings(config, limits.pressure_max_pa, limits.pressure_slew_pa_per_s))
    pull_n = muscle.area * limits.pressure_max_pa * muscle.shape(0.0)
    if not config.load_force_n < pull_n:
        raise ConfigError(
            f"{prefix}.load_force_n",
            f"{config.load_force_n:g} N: the muscle pulls at most {pull_n:.4g} N "
            "(Eq. 1 at rig.limits.pressure_max_pa and no contraction), so no pressure holds it",
        )


def check_same_muscle(config: CftocConfig, parameters: Mapping[str, Any], prefix: str) -> None:
    """Each NOMINAL_GEOMETRY value of the block equals plant.params' of the same name (where the plant
    has it): a typo in either would otherwise run a law designed on another muscle without a word."""
    plant = parameters.get("plant")
    plant_params = plant.get("params") if isinstance(plant, Mapping) else None
    if not isinstance(plant_params, Mapping):
        return  # the plant's own loader names what is missing
    for name in NOMINAL_GEOMETRY:
        theirs = plant_params.get(name)
        if isinstance(theirs, (int, float)) and float(theirs) != getattr(config, name):
            raise ConfigError(
                f"{prefix}.{name}",
                f"{getattr(config, name)!r} differs from plant.params.{name} {float(theirs)!r}; make them "
                f"equal, or set {prefix}.model_mismatch: true if the law is designed on another muscle on purpose",
            )
