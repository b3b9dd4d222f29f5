"""Control-law step time per controller, in-process: median and p99 of `law.compute` (us).

    .venv/bin/python bench/law_step_time.py [--steps 3000]

Wall time and CPU time (the process's, every thread) per call: on a loaded machine the CPU time is
the figure that says what the law costs, the wall time what a loop would have waited.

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


def time_law(rig_name: str, controller: str, scenario: str, steps: int) -> tuple[np.ndarray, np.ndarray, object]:
    """Wall and CPU (this process, every thread) microseconds of each solving `law.compute`, and the law."""
    params = read_rig_file(CONFIG / f"{rig_name}.yaml")
    rig = rig_section(params)
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    law = build_law(rig, params, controller)
    reference = load_scenario(params, scenario, len(rig.outputs))
    decimation = getattr(law, "decimation", 1)
    samples, cpu = [], []
    applied = np.full(len(rig.chambers), rig.limits.safe_pressure_pa)
    law.reset(plant.measure(), applied)
    for k in range(steps * decimation):
        t = k * rig.timing.period_s
        measurement = plant.measure()
        ref = reference(t)
        started, cpu_started = time.perf_counter_ns(), time.process_time_ns()
        command = law.compute(t, measurement, ref)
        elapsed, cpu_elapsed = time.perf_counter_ns() - started, time.process_time_ns() - cpu_started
        if k % decimation == 0:  # the steps that solve (a decimating law holds in between)
            samples.append(elapsed / 1e3)
            cpu.append(cpu_elapsed / 1e3)
        plant.advance(np.clip(command, rig.limits.pressure_min_pa, rig.limits.pressure_max_pa))
    return np.array(samples), np.array(cpu), law


def ratio(value: float) -> str:
    return f"{value:.0f}x" if value >= 10 else f"{value:.2f}x"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed law steps per case")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}; {args.steps} steps per case")
    print(
        "| rig | controller | wall median (us) | wall p99 (us) | wall max (us) | CPU median (us) | CPU p99 (us) "
        "| paper's 10 ms / CPU median |\n|---|---|---|---|---|---|---|---|"
    )
    cftoc_counts = []
    for rig_name, controller, scenario in CASES:
        samples, cpu, law = time_law(rig_name, controller, scenario, args.steps)
        median = float(np.median(cpu))
        print(
            f"| {rig_name} | {controller} | {np.median(samples):.1f} | {np.percentile(samples, 99):.1f} | "
            f"{samples.max():.0f} | {median:.1f} | {np.percentile(cpu, 99):.1f} | {ratio(10_000 / median)} |"
        )
        if hasattr(law, "counts"):  # CFTOC: how many solving steps used the table, fell back online, were infeasible
            cftoc_counts.append(f"{controller}: {law.counts}")
    print("\nCFTOC steps by path: " + "; ".join(cftoc_counts))


if __name__ == "__main__":
    main()
