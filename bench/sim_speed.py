"""In-process simulation speed per rig: simulated seconds per wall second (median of repeats).

    .venv/bin/python bench/sim_speed.py [--repeats 5] [--duration 10]

Runs each rig's default controller and scenario through `pam_tools.inprocess` (plant,
regulator, law, reference; no DDS). Prints a Markdown table. Figures, not a pass/fail.
Wall-clock and CPU-time speeds: on a shared, loaded machine the CPU figure (simulated s per
s of this process's CPU time) is the one that says what the code costs.
"""

from __future__ import annotations

import argparse
import os

# one BLAS thread, as one campaign worker per core should have: with OpenBLAS's default threads the
# arm's per-run LQR design (scipy, ~20 ms) runs a second thread and the arm reads 42-55x instead of
# ~140x per CPU s (speed helper, 2026-12-13); set before numpy is imported
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import platform
import statistics
import time
from pathlib import Path

from pam_interfaces.rig import read_rig_file
from pam_tools.inprocess import run_inprocess

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")
CONFIG = Path(__file__).resolve().parents[1] / "config"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per repeat")
    args = parser.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}; {args.repeats} repeats of {args.duration:g} s simulated; "
        f"load average {os.getloadavg()[0]:.1f} at start (other jobs inflate even the CPU figure)"
    )
    print(
        "| rig | control rate (Hz) | integration step (ms) | sim s per wall s (median) | min | max "
        "| sim s per CPU s (median) |"
    )
    print("|---|---|---|---|---|---|---|")
    for rig in RIGS:
        params = read_rig_file(CONFIG / f"{rig}.yaml")
        defaults = params["rig"]["defaults"]
        timing = params["rig"]["timing"]
        speeds, cpu_speeds = [], []
        for _ in range(args.repeats):
            started, cpu_started = time.perf_counter(), time.process_time()
            run_inprocess(params, defaults["controller"], defaults["scenario"], args.duration)
            speeds.append(args.duration / (time.perf_counter() - started))
            cpu_speeds.append(args.duration / (time.process_time() - cpu_started))
        print(
            f"| {rig} | {timing['control_rate_hz']:g} | {timing['integration_step_s'] * 1e3:g} | "
            f"{statistics.median(speeds):.0f}x | {min(speeds):.0f}x | {max(speeds):.0f}x | "
            f"{statistics.median(cpu_speeds):.0f}x |"
        )


if __name__ == "__main__":
    main()
