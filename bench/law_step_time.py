"""Control-law step time per controller, in-process: median and p99 of `law.compute` (us).

    .venv/bin/python bench/law_step_time.py [--steps 3000]

Each law runs closed loop on its paper's rig (plant stepped between calls, not timed).
Printed beside the CFTOC paper's 10-15 ms per cycle (MATLAB/LabVIEW on an i7) and the
project goal of <= 50 us (<= 20 us explicit CFTOC, <= 1 ms online CFTOC).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from pam_control.laws import build_law
from pam_control.reference import load_scenario
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.plant import Plant

CONFIG = Path(__file__).resolve().parents[1] / "config"
CASES = (
    ("single_pam", "pid", "steps"),
    ("single_pam", "cftoc", "pulse"),
    ("single_pam", "cftoc_e11", "pulse"),
    ("single_pam", "cftoc_online", "pulse"),
    ("single_pam_horizontal", "zn_pid_relay", "tune_then_steps"),
    ("ankle", "computed_torque_pid", "sinusoid_1hz"),
    ("dual_pam_arm", "lqr", "raise_shoulder"),
    ("cylinder_force", "pid", "force_steps"),
    ("cylinder_force", "fuzzy_eso_blf", "experiment_1"),
    ("cylinder_force", "pressure_pid", "experiment_1"),
)


def time_law(rig_name: str, controller: str, scenario: str, steps: int) -> tuple[np.ndarray, object]:
    params = read_rig_file(CONFIG / f"{rig_name}.yaml")
    rig = rig_section(params)
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    law = build_law(rig, params, controller)
    reference = load_scenario(params, scenario, len(rig.outputs))
    decimation = getattr(law, "decimation", 1)
    samples = []
    applied = np.full(len(rig.chambers), rig.limits.safe_pressure_pa)
    law.reset(plant.measure(), applied)
    for k in range(steps * decimation):
        t = k * rig.timing.period_s
        measurement = plant.measure()
        ref = reference(t)
        started = time.perf_counter_ns()
        command = law.compute(t, measurement, ref)
        elapsed = time.perf_counter_ns() - started
        if k % decimation == 0:  # the steps that solve (a decimating law holds in between)
            samples.append(elapsed / 1e3)
        plant.advance(np.clip(command, rig.limits.pressure_min_pa, rig.limits.pressure_max_pa))
    return np.array(samples), law


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed law steps per case")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}; {args.steps} steps per case")
    print("| rig | controller | median (us) | p99 (us) | max (us) | vs paper's 10 ms |")
    print("|---|---|---|---|---|---|")
    cftoc_counts = []
    for rig_name, controller, scenario in CASES:
        samples, law = time_law(rig_name, controller, scenario, args.steps)
        median = float(np.median(samples))
        print(
            f"| {rig_name} | {controller} | {median:.1f} | {np.percentile(samples, 99):.1f} | "
            f"{samples.max():.0f} | {10_000 / median:.0f}x faster |"
        )
        if hasattr(law, "counts"):  # CFTOC: how many solving steps used the table, fell back online, were infeasible
            cftoc_counts.append(f"{controller}: {law.counts}")
    print("\nCFTOC steps by path: " + "; ".join(cftoc_counts))


if __name__ == "__main__":
    main()
