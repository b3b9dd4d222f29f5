"""The CFTOC paper's S(P), D(P) identification (Eq. 20-23) on the single-PAM rig, in-process.

    python -m pam_tools.calibrate.pwa config/single_pam.yaml

Inflation: from the relaxed muscle, steps to P (0.5..6 bar); x_max and the 63 % time tau
give S = (Fce(P, x_max) - F_L) / x_max (Eq. 22) and D = tau S (Eq. 23). Deflation: from
6 bar down to P for S; relaxation from P to 0 bar for tau, D = tau S_deflation(P). Prints
the tables as YAML lines for the `cftoc` block; they are the paper's Fig. 7-8 made on the
simulated rig.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import cast

import numpy as np

from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.models.single_pam import SinglePamModel
from pam_sim.plant import Plant


def _settle(plant: Plant, pressure_pa: float, seconds: float) -> np.ndarray:
    periods = round(seconds / plant.period_s)
    trace = np.empty(periods)
    for k in range(periods):
        plant.advance(np.array([pressure_pa]))
        trace[k] = plant.model.measured_outputs(plant.state)[0][0]
    return trace


def _tau(trace: np.ndarray, start: float, period_s: float) -> float:
    final = trace[-1]
    reached = np.nonzero(np.abs(trace - start) >= 0.632 * abs(final - start))[0]
    return float((reached[0] + 1) * period_s) if len(reached) else float("nan")


def time_constant(trace: np.ndarray, start: float, period_s: float) -> float:
    """63 % time [s] of a step response sampled every period (a simulated or a recorded trace)."""
    return _tau(np.asarray(trace, dtype=float), start, period_s)


def apparent_spring(model: SinglePamModel, pressure_pa: float, contraction_m: float) -> float:
    """CFTOC paper Eq. 22: S = (Fce(P, x_max) - F_L) / x_max at a step's final contraction."""
    return (model.contractile_force(pressure_pa, contraction_m) - model.params.load_force_n) / contraction_m


def identify(parameters: dict, pressures_pa: np.ndarray, hold_s: float = 12.0) -> dict[str, list[float]]:
    """Apparent S and D per mode at `pressures_pa` (CFTOC paper Section IV-A, on the simulation)."""
    rig = rig_section(parameters)
    s_inf, d_inf, s_def, d_def = [], [], [], []
    for pressure in pressures_pa:
        plant = Plant(parameters["plant"], rig.timing.period_s, rig.timing.integration_step_s)
        model = cast(SinglePamModel, plant.model)  # Eq. 22 needs the single-PAM model's Fce
        _settle(plant, 0.0, 1.0)
        start = float(plant.state[0])
        trace = _settle(plant, pressure, hold_s)
        x_max = float(trace[-1])
        s = (model.contractile_force(pressure, x_max) - model.params.load_force_n) / x_max  # Eq. 22
        s_inf.append(s)
        d_inf.append(_tau(trace, start, plant.period_s) * s)  # Eq. 23
        plant = Plant(parameters["plant"], rig.timing.period_s, rig.timing.integration_step_s)
        model = cast(SinglePamModel, plant.model)
        _settle(plant, 6e5, hold_s)
        x_final = float(_settle(plant, pressure, hold_s)[-1])
        s = (model.contractile_force(pressure, x_final) - model.params.load_force_n) / x_final
        s_def.append(s)
        plant = Plant(parameters["plant"], rig.timing.period_s, rig.timing.integration_step_s)
        start = float(_settle(plant, pressure, hold_s)[-1])
        relax = _settle(plant, 0.0, hold_s)
        d_def.append(_tau(relax, start, plant.period_s) * s)
    return {
        "spring_inflation_n_per_m": s_inf,
        "damping_inflation_n_s_per_m": d_inf,
        "spring_deflation_n_per_m": s_def,
        "damping_deflation_n_s_per_m": d_def,
    }


def build_parser() -> argparse.ArgumentParser:
    """`python -m pam_tools.calibrate.pwa`'s command line (the docs' reference lists it from here)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", type=Path, help="a single_pam rig file")
    parser.add_argument("--step-kpa", type=float, default=50.0, help="pressure increment (paper: 25 kPa)")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    pressures = np.arange(50e3, 600e3 + 1.0, args.step_kpa * 1e3)
    tables = identify(read_rig_file(args.rig), pressures)
    print("        table_pressure_pa: [" + ", ".join(f"{p:.1f}" for p in pressures) + "]")
    for key, values in tables.items():
        print(f"        {key}: [" + ", ".join(f"{v:.1f}" for v in values) + "]")


if __name__ == "__main__":
    main()
