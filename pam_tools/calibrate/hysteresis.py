"""Identification workflow of the fuzzy-ESO paper: excite (Eq. 43), record, fit Eq. 9 (form of Eq. 42).

    python -m pam_tools.calibrate.hysteresis config/cylinder_force.yaml --out config/cylinder_force_hysteresis.yaml

Drives the cylinder plant open loop (in-process, the same plant objects as `plant_sim`)
with u(t) = 1.1 + 1.1 sin(0.8 t - pi/2) for t <= 1.25 pi, then 1.2 + sin(0.8 t - pi/2),
records chamber pressure and contact force at the rig rate, and fits the direct inverse
model (5 polynomial terms + 8 play operators at r = 0, 0.125, .., 0.875, the paper's
thresholds) by bounded linear least squares, scanning k_h, on the force clipped at 0 as the
planner clips it. Prints the pressure RMSE next to the paper's 0.0217 bar and writes the
parameters to a YAML, with `plant_sha256_16`: a hash of what the record depends on (the rig's
`plant` section and timing), so pasting the result into the rig's controller blocks does not
make it stale, and a changed plant does (a test compares it). The controller blocks of the
rig hold a copy of `inverse_hysteresis` (ROS parameter files cannot include one another).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import lsq_linear

from pam_control.hysteresis import (
    DirectInverseHysteresis,
    InverseHysteresisConfig,
    classical_play,
    comparison_model,
    contact_force,
    regressors,
)
from pam_interfaces.rig import read_rig_file, rig_section
from pam_interfaces.units import PA_PER_BAR
from pam_sim.plant import Plant

PAPER_THRESHOLDS = (0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875)
PAPER_RMSE_BAR = 0.0217
PAPER_COMPARISON_RMSE_BAR = 0.0859
# Eq. 44's thresholds as printed (they only make sense on a normalised input: applied to f = k_h F)
COMPARISON_THRESHOLDS = (0.0, 0.0029772, 0.001587, 0.0045558, 0.013111, 0.026393, 0.047911, 0.057768, 0.068907, 0.11935)


def identification_hash(parameters: dict) -> str:
    """16 hex digits of SHA-256 over what `record_excitation` depends on: plant section and timing."""
    basis = {"plant": parameters["plant"], "timing": parameters["rig"]["timing"]}
    return hashlib.sha256(json.dumps(basis, sort_keys=True).encode()).hexdigest()[:16]


def excitation(t: float) -> float:
    """fuzzy-ESO paper Eq. 43 (valve input units)."""
    if t <= 1.25 * math.pi:
        return 1.1 + 1.1 * math.sin(0.8 * t - math.pi / 2)
    return 1.2 + math.sin(0.8 * t - math.pi / 2)


@dataclass
class Record:
    t_s: np.ndarray
    pressure_bar: np.ndarray
    force_n: np.ndarray


def record_excitation(parameters: dict, duration_s: float) -> Record:
    """Open-loop run of the rig's plant under Eq. 43; pressure and force sensors as measured."""
    rig = rig_section(parameters)
    plant = Plant(parameters["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    valve = parameters["plant"]["params"]
    gain = valve["valve_a"] / valve["valve_c"]  # bar per valve unit
    n = round(duration_s / rig.timing.period_s)
    t, p, f = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        t[k] = k * rig.timing.period_s
        m = plant.measure()
        p[k], f[k] = m.pressure_pa[0] / PA_PER_BAR, m.position[0]
        plant.advance(np.array([gain * excitation(t[k]) * PA_PER_BAR]))
    return Record(t, p, f)


def fit(
    record: Record, k_values: np.ndarray, degree: int = 5, thresholds: tuple[float, ...] = PAPER_THRESHOLDS
) -> tuple[InverseHysteresisConfig, float]:
    """Best (config, RMSE bar) over the k_h grid; w_1 >= 0, w_j <= 0 (Eq. 9's sign conditions)."""
    n = len(thresholds)
    lower = np.r_[np.full(degree, -np.inf), 0.0, np.full(n - 1, -np.inf)]
    upper = np.r_[np.full(degree, np.inf), np.inf, np.zeros(n - 1)]
    best: tuple[InverseHysteresisConfig, float] | None = None
    for k_h in k_values:
        a = regressors(record.force_n, float(k_h), thresholds, degree)
        solution = lsq_linear(a, record.pressure_bar, bounds=(lower, upper), method="bvls")
        rmse = float(np.sqrt(np.mean((a @ solution.x - record.pressure_bar) ** 2)))
        if best is None or rmse < best[1]:
            config = InverseHysteresisConfig(
                k_h=float(k_h),
                thresholds=tuple(thresholds),
                poly=tuple(float(v) for v in solution.x[:degree]),
                weights=tuple(float(v) for v in solution.x[degree:]),
            )
            best = (config, rmse)
    assert best is not None
    return best


def replay_rmse(config: InverseHysteresisConfig, record: Record) -> float:
    """RMSE [bar] of the online model (stateful) on the record: checks fit and runtime agree."""
    model = DirectInverseHysteresis(config)
    model.reset(float(record.force_n[0]))
    predicted = np.array([model(float(f)) for f in record.force_n])
    return float(np.sqrt(np.mean((predicted - record.pressure_bar) ** 2)))


def fit_comparison(record: Record, k_h: float, degree: int = 9) -> float:
    """RMSE [bar] of the Eq. 44 comparison model fitted by nonlinear least squares (scipy)."""
    from scipy.optimize import least_squares

    plays = classical_play(k_h * contact_force(record.force_n), COMPARISON_THRESHOLDS)
    n = plays.shape[1]
    start_w = np.r_[1.0, np.zeros(n - 1)]
    start_c = np.polyfit(plays[:, 0], record.pressure_bar, degree)[::-1][1:]  # no constant term in Eq. 44

    def residual(x: np.ndarray) -> np.ndarray:
        return comparison_model(plays, x[:degree], x[degree:]) - record.pressure_bar

    result = least_squares(residual, np.r_[start_c, start_w], method="lm", max_nfev=4000)
    return float(np.sqrt(np.mean(result.fun**2)))


def build_parser() -> argparse.ArgumentParser:
    """`python -m pam_tools.calibrate.hysteresis`'s command line (the docs' reference lists it from here)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", type=Path, help="rig YAML of the cylinder (config/cylinder_force.yaml)")
    parser.add_argument("--duration", type=float, default=40.0, help="s of excitation (default 40)")
    parser.add_argument("--out", type=Path, help="where to write the identified parameters (YAML)")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    parameters = read_rig_file(args.rig)
    record = record_excitation(parameters, args.duration)
    config, rmse = fit(record, np.linspace(0.01, 0.1, 19))  # RMSE is flat near its minimum (~0.06-0.08)
    online = replay_rmse(config, record)
    print(
        f"direct inverse model (Eq. 42 form): k_h = {config.k_h:.4f}, pressure RMSE {rmse:.4f} bar "
        f"(online replay {online:.4f} bar); paper, on hardware: {PAPER_RMSE_BAR} bar"
    )
    comparison = fit_comparison(record, config.k_h)
    print(
        f"comparison model (Eq. 44, 9 polynomial terms x 10 play operators): pressure RMSE {comparison:.4f} bar; "
        f"paper, on hardware: {PAPER_COMPARISON_RMSE_BAR} bar"
    )
    if args.out:
        document = {
            "inverse_hysteresis": {
                "k_h": config.k_h,
                "thresholds": list(config.thresholds),
                "poly": list(config.poly),
                "weights": list(config.weights),
            },
            "identification": {
                "rig_file": str(args.rig),
                "plant_sha256_16": identification_hash(parameters),
                "excitation": "fuzzy-ESO paper Eq. 43",
                "duration_s": args.duration,
                "rmse_bar": rmse,
                "online_rmse_bar": online,
                "comparison_model_rmse_bar": comparison,
            },
        }
        args.out.write_text(
            "# Written by `python -m pam_tools.calibrate.hysteresis`; do not edit by hand.\n"
            + yaml.safe_dump(document, sort_keys=False)
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
