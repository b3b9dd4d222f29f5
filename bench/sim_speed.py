"""In-process simulation speed per rig and kernel path: simulated seconds per wall second (median of repeats).

    .venv/bin/python bench/sim_speed.py [--repeats 5] [--duration 10] [--kernels python,numba,numba+loop] [--rigs ...]

Runs each rig's default controller and scenario through `pam_loop.inprocess` (plant,
regulator, law, reference; no DDS) on each kernel path (`pam_control.compiled`: the
pure-Python reference, and numba where a model or law has a kernel), the paths' repeats
interleaved: `python` and `numba` run the Python tick loop (`run_inprocess(loop="python")`),
`numba+loop` lets `run_inprocess` take the compiled whole-run loop where the rig has one
(`pam_loop.fastloop`; the `loop` column says which ran). Prints a Markdown table.
Figures, not a pass/fail. Wall-clock and CPU-time speeds: on a shared, loaded machine the CPU
figure (simulated s per s of this process's CPU time) is the one that says what the code costs.
A warm-up run per rig and path first (it compiles or loads the numba kernels and the compiled
loop: their first-call cost is not in the figures).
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

from machine import cpu_model  # bench/: the script's directory, on sys.path

from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")
# label -> (kernel path, run_inprocess loop): the Python tick loop on each kernel path, and the compiled one
PATHS = {"python": ("python", "python"), "numba": ("numba", "python"), "numba+loop": ("numba", "auto")}
CONFIG = Path(__file__).resolve().parents[1] / "config"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per repeat")
    parser.add_argument(
        "--kernels", default="python,numba,numba+loop", help="comma-separated paths (python, numba, numba+loop)"
    )
    parser.add_argument("--rigs", default=",".join(RIGS), help="comma-separated rig names")
    args = parser.parse_args()
    kernels = tuple(args.kernels.split(","))
    unknown = sorted(set(kernels) - set(PATHS))
    if unknown:
        parser.error(f"unknown kernel path {unknown[0]!r} (known: {', '.join(PATHS)})")
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} CPUs, {platform.python_implementation()} "
        f"{platform.python_version()}; {args.repeats} repeats of {args.duration:g} s simulated; "
        f"load average {os.getloadavg()[0]:.1f} at start (other jobs inflate even the CPU figure)"
    )
    print(
        "| rig | control rate (Hz) | integration step (ms) | kernel path | loop | sim s per wall s (median) | min "
        "| max | sim s per CPU s (median) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for rig in args.rigs.split(","):
        params = read_rig_file(CONFIG / f"{rig}.yaml")
        defaults = params["rig"]["defaults"]
        timing = params["rig"]["timing"]
        speeds: dict[str, list[float]] = {kernel: [] for kernel in kernels}
        cpu_speeds: dict[str, list[float]] = {kernel: [] for kernel in kernels}
        loops: dict[str, str] = {}
        for kernel in kernels:  # warm-up: numba's first call compiles (or loads its cache)
            kernel_path, loop = PATHS[kernel]
            run = run_inprocess(
                params, defaults["controller"], defaults["scenario"], 0.1, kernel=kernel_path, loop=loop
            )
            loops[kernel] = run.loop
        for _ in range(args.repeats):
            for kernel in kernels:
                kernel_path, loop = PATHS[kernel]
                started, cpu_started = time.perf_counter(), time.process_time()
                run_inprocess(
                    params, defaults["controller"], defaults["scenario"], args.duration, kernel=kernel_path, loop=loop
                )
                speeds[kernel].append(args.duration / (time.perf_counter() - started))
                cpu_speeds[kernel].append(args.duration / (time.process_time() - cpu_started))
        for kernel in kernels:
            wall = speeds[kernel]
            print(
                f"| {rig} | {timing['control_rate_hz']:g} | {timing['integration_step_s'] * 1e3:g} | {kernel} | "
                f"{loops[kernel]} | {statistics.median(wall):.0f}x | {min(wall):.0f}x | {max(wall):.0f}x | "
                f"{statistics.median(cpu_speeds[kernel]):.0f}x |"
            )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
