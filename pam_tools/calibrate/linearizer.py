"""The ZN paper's static linearizer: open-loop steady states of a single-chamber rig.

    python -m pam_tools.calibrate.linearizer config/single_pam_horizontal.yaml

Steps the plant (in-process, the `plant_sim` objects) through pressures from low to high,
each held `--hold` s, and prints the (output, pressure) table to paste into a `zn_pid`
block as `linearizer_output` / `linearizer_pressure_pa`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.plant import Plant


def steady_states(parameters: dict, pressures_pa: np.ndarray, hold_s: float) -> np.ndarray:
    """Measured main output after holding each pressure, rising (inflation side)."""
    rig = rig_section(parameters)
    plant = Plant(parameters["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    periods = round(hold_s / rig.timing.period_s)
    outputs = []
    for pressure in pressures_pa:
        for _ in range(periods):
            plant.advance(np.array([pressure]))
        outputs.append(float(np.mean([plant.measure().position[0] for _ in range(20)])))
    return np.array(outputs)


def build_parser() -> argparse.ArgumentParser:
    """`python -m pam_tools.calibrate.linearizer`'s command line (the docs' reference lists it from here)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", type=Path, help="a single-chamber rig file")
    parser.add_argument("--points", type=int, default=12, help="pressure levels, low to high")
    parser.add_argument("--hold", type=float, default=3.0, help="s per pressure")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    parameters = read_rig_file(args.rig)
    rig = rig_section(parameters)
    pressures = np.linspace(rig.limits.pressure_min_pa, rig.limits.pressure_max_pa * 0.95, args.points)
    outputs = steady_states(parameters, pressures, args.hold)
    keep = np.concatenate(([True], np.diff(outputs) > 0))
    print("linearizer_output: [" + ", ".join(f"{v:.6g}" for v in outputs[keep]) + "]")
    print("linearizer_pressure_pa: [" + ", ".join(f"{p:.1f}" for p in pressures[keep]) + "]")


if __name__ == "__main__":
    main()
