"""CPU time of an in-process run of each rig's default, this checkout against another one, pair by pair.

    .venv/bin/python bench/ab_checkouts.py BASE_CHECKOUT [--pairs 30] [--restarts 5] [--duration 60] [--rigs a,b]
        [--kernel numba|python]

BASE_CHECKOUT is another tree of this project (e.g. `git worktree add --detach /tmp/base <commit>`).
Two persistent worker processes, one per tree, run the same rig's default controller and scenario
(`run_inprocess`) in turn, A B then B A, so a drift of the shared machine's speed hits both sides of
a pair alike; each pair's ratio is new CPU s / base CPU s, and the table gives the median and the
quartiles of those ratios (below 1: this checkout is faster). The pairs are spread over `--restarts`
fresh pairs of workers: one process's ratio is steady, but it differs from the next process's by up
to 20 % for the compiled loops (where each process's code and arrays fall in memory), so one pair of
processes is one sample; the last column gives the range of the per-process medians. Both workers
run this interpreter; each imports its own tree's code (its path first on sys.path). Figures, not a
pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from machine import cpu_model  # bench/: the script's directory, on sys.path

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")
HERE = Path(__file__).resolve().parents[1]

# The worker: reads `rig duration` lines, answers each with the run's CPU seconds (JSON). The module
# path is the tree's own (`pam_loop/` or, before the rooms by job, `pam_tools/`): never the other tree's.
WORKER = r"""
import importlib, json, os, sys, time
root = sys.argv[1]
sys.path.insert(0, root)
from pam_interfaces.rig import read_rig_file
layout = "pam_loop" if os.path.exists(f"{root}/pam_loop/inprocess.py") else "pam_tools"
inprocess = importlib.import_module(f"{layout}.inprocess")
run_inprocess = inprocess.run_inprocess
print(json.dumps({"code": inprocess.__file__}), flush=True)
for line in sys.stdin:
    rig, duration = line.split()
    params = read_rig_file(f"{root}/config/{rig}.yaml")
    defaults = params["rig"]["defaults"]
    started = time.process_time()
    run = run_inprocess(params, defaults["controller"], defaults["scenario"], float(duration))
    print(json.dumps({"cpu_s": time.process_time() - started, "loop": run.loop}), flush=True)
"""


class Worker:
    """One tree's persistent process."""

    def __init__(self, root: Path, kernel: str) -> None:
        env = {**os.environ, "PAM_KERNEL": kernel}
        self.process = subprocess.Popen(
            [sys.executable, "-c", WORKER, str(root)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=root,
            env=env,
        )
        self.code = json.loads(self._read())["code"]
        if not self.code.startswith(f"{root}/"):
            raise SystemExit(f"the worker of {root} imported {self.code}: not its tree's code")

    def _read(self) -> str:
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        if not line:
            raise SystemExit(f"worker failed (exit {self.process.wait()}); its error is above")
        return line

    def run(self, rig: str, duration: float) -> dict:
        assert self.process.stdin is not None
        self.process.stdin.write(f"{rig} {duration}\n")
        self.process.stdin.flush()
        return json.loads(self._read())

    def close(self) -> None:
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait()


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """First quartile, median, third quartile."""
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return q1, q2, q3


def pair_ratios(rig: str, pairs: int, duration: float, kernel: str, base_root: Path) -> tuple[list[float], ...]:
    """`pairs` ABBA pairs of `rig` on a fresh worker of each tree: (new CPU s, base CPU s, ratios, loops)."""
    new, base = Worker(HERE, kernel), Worker(base_root, kernel)
    try:
        loops = [new.run(rig, 0.2)["loop"], base.run(rig, 0.2)["loop"]]  # warm-up: imports, numba caches
        new_cpu, base_cpu, ratios = [], [], []
        for pair in range(pairs):
            order = (new, base) if pair % 2 == 0 else (base, new)
            first, second = (worker.run(rig, duration)["cpu_s"] for worker in order)
            n, b = (first, second) if pair % 2 == 0 else (second, first)
            new_cpu.append(n)
            base_cpu.append(b)
            ratios.append(n / b)
    finally:
        new.close()
        base.close()
    return new_cpu, base_cpu, ratios, loops


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("base", type=Path, help="the other checkout (the base of the comparison)")
    parser.add_argument("--pairs", type=int, default=30, help="pairs per rig, over all restarts")
    parser.add_argument("--restarts", type=int, default=5, help="fresh worker processes per rig (see below)")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated s per run")
    parser.add_argument("--rigs", default=",".join(RIGS))
    parser.add_argument("--kernel", choices=("numba", "python"), default="numba", help="PAM_KERNEL of both")
    args = parser.parse_args()
    if not (args.base / "config").is_dir():
        parser.error(f"{args.base} is not a checkout of this project (no config/)")
    base_root = args.base.resolve()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start; "
        f"PAM_KERNEL={args.kernel}; {args.pairs} pairs of {args.duration:g} s simulated per rig, on "
        f"{args.restarts} fresh pairs of workers"
    )
    print(
        "| rig | loop (new / base) | CPU s per run new (median) | base | new / base: median of pair ratios "
        "| IQR | per worker pair (medians) |"
    )
    print("|---|---|---|---|---|---|---|")
    per_restart = max(1, round(args.pairs / args.restarts))
    for rig in args.rigs.split(","):
        new_cpu, base_cpu, ratios, medians, loops = [], [], [], [], ["", ""]
        for _ in range(args.restarts):
            n, b, r, loops = pair_ratios(rig, per_restart, args.duration, args.kernel, base_root)
            new_cpu += n
            base_cpu += b
            ratios += r
            medians.append(statistics.median(r))
        q1, q2, q3 = quartiles(ratios)
        print(
            f"| {rig} | {loops[0]} / {loops[1]} | {statistics.median(new_cpu):.3f} | "
            f"{statistics.median(base_cpu):.3f} | {q2:.3f} | {q1:.3f}-{q3:.3f} | "
            f"{min(medians):.3f}-{max(medians):.3f} |",
            flush=True,
        )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
