"""Step time of the object API: each kernel-backed law's `compute` and the regulator's tick, median us.

    .venv/bin/python bench/law_step.py [--steps 3000] [--kernels python,numba] [--json FILE]

What the node graph and the Python in-process loop call once per control period: a law's
`compute` (`pid`, `fuzzy_eso_blf`, `pressure_pid`, `lqr`) and the regulator's
`check_stale(t)` + `apply(setpoint, t)`, each on its paper's rig in closed loop (the plant
advanced between the calls, untimed), on each kernel path (`pam_control.compiled`: PAM_KERNEL).
The first 200 steps warm up (numba loads its machine code at a signature's first call) and are
not timed. Prints the machine, the date and a Markdown table; `--json` also writes the medians
(for an A/B of two checkouts, run alternately: `{"rig/piece/path": median_us}`). Figures, not a
pass/fail.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as a campaign worker has

import numpy as np
from machine import cpu_model  # bench/: the script's directory, on sys.path

from pam_control.compiled import kernel_override
from pam_control.laws import build_law
from pam_control.reference import load_scenario
from pam_control.regulator import PressureRegulator
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.plant import Plant

CONFIG = Path(__file__).resolve().parents[1] / "config"
CASES = (  # rig, controller, scenario
    ("single_pam", "pid", "steps"),
    ("cylinder_force", "fuzzy_eso_blf", "experiment_1"),
    ("cylinder_force", "pressure_pid", "experiment_1"),
    ("dual_pam_arm", "lqr", "raise_shoulder"),
)
WARM_UP = 200


def time_case(rig_name: str, controller: str, scenario: str, steps: int) -> tuple[list[float], list[float]]:
    """(law compute us, regulator tick us) per step, closed loop, on the kernel path in force."""
    params = read_rig_file(CONFIG / f"{rig_name}.yaml")
    rig = rig_section(params)
    period = rig.timing.period_s
    plant = Plant(params["plant"], period, rig.timing.integration_step_s)
    law: Any = build_law(rig, params, controller)
    reference = load_scenario(params, scenario, len(rig.outputs))
    regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), period)
    law_us, regulator_us = [], []
    clock = time.perf_counter_ns
    for k in range(steps + WARM_UP):
        t = k * period
        measurement = plant.measure()
        ref = reference(t)
        if k == 0:
            law.reset(measurement, regulator.applied)
        started = clock()
        setpoint = law.compute(t, measurement, ref)
        law_done = clock()
        regulator.check_stale(t)
        applied = regulator.apply(setpoint, t)
        regulator_done = clock()
        if k >= WARM_UP:
            law_us.append((law_done - started) / 1e3)
            regulator_us.append((regulator_done - law_done) / 1e3)
        plant.advance(applied)
    return law_us, regulator_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per case and path")
    parser.add_argument("--kernels", default="python,numba", help="comma-separated kernel paths")
    parser.add_argument("--json", type=Path, help="also write the medians here")
    args = parser.parse_args()
    now = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    print(f"machine: {cpu_model()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; {now}")
    print(f"{args.steps} timed steps per case; load average {os.getloadavg()[0]:.1f} at start")
    print("| rig | piece | kernel path | median (us) | p90 (us) |")
    print("|---|---|---|---|---|")
    medians: dict[str, float] = {}
    for rig_name, controller, scenario in CASES:
        for kernel in args.kernels.split(","):
            with kernel_override(kernel):
                law_us, regulator_us = time_case(rig_name, controller, scenario, args.steps)
            pieces = ((f"law {controller}", law_us), (f"regulator ({controller}'s setpoints)", regulator_us))
            for piece, samples in pieces:
                median = float(np.median(samples))
                medians[f"{rig_name}/{piece}/{kernel}"] = median
                print(f"| {rig_name} | {piece} | {kernel} | {median:.2f} | {np.percentile(samples, 90):.2f} |")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    if args.json:
        args.json.write_text(json.dumps(medians, indent=1))


if __name__ == "__main__":
    main()
