"""CPU time of an in-process run of each rig's default, this checkout against another one, pair by pair.

    .venv/bin/python bench/ab_checkouts.py BASE_CHECKOUT [--pairs 30] [--duration 60] [--rigs a,b]
        [--kernel numba|python]

BASE_CHECKOUT is another tree of this project (e.g. `git worktree add --detach /tmp/base <commit>`).
Two persistent worker processes, one per tree, run the same rig's default controller and scenario
(`run_inprocess`) in turn, A B then B A, so a drift of the shared machine's speed hits both sides of
a pair alike; each pair's ratio is new CPU s / base CPU s, and the table gives the median and the
quartiles of those ratios (below 1: this checkout is faster). Both workers run this interpreter; each
imports its own tree's code (its path first on sys.path), which it reports. Figures, not a pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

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


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), or the machine type."""
    for line in Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else ():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.machine()


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """First quartile, median, third quartile."""
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return q1, q2, q3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("base", type=Path, help="the other checkout (the base of the comparison)")
    parser.add_argument("--pairs", type=int, default=30)
    parser.add_argument("--duration", type=float, default=60.0, help="simulated s per run")
    parser.add_argument("--rigs", default=",".join(RIGS))
    parser.add_argument("--kernel", choices=("numba", "python"), default="numba", help="PAM_KERNEL of both")
    args = parser.parse_args()
    if not (args.base / "config").is_dir():
        parser.error(f"{args.base} is not a checkout of this project (no config/)")
    new, base = Worker(HERE, args.kernel), Worker(args.base.resolve(), args.kernel)
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} CPUs, load average "
        f"{os.getloadavg()[0]:.1f} at start; PAM_KERNEL={args.kernel}; {args.pairs} pairs of "
        f"{args.duration:g} s simulated\nnew: {new.code}\nbase: {base.code}"
    )
    print("| rig | loop (new / base) | CPU s per run new (median) | base | new / base: median of pair ratios | IQR |")
    print("|---|---|---|---|---|---|")
    try:
        for rig in args.rigs.split(","):
            loops = (new.run(rig, 0.2)["loop"], base.run(rig, 0.2)["loop"])  # warm-up: imports, numba caches
            new_cpu, base_cpu, ratios = [], [], []
            for pair in range(args.pairs):
                order = (new, base) if pair % 2 == 0 else (base, new)
                first, second = (worker.run(rig, args.duration)["cpu_s"] for worker in order)
                n, b = (first, second) if pair % 2 == 0 else (second, first)
                new_cpu.append(n)
                base_cpu.append(b)
                ratios.append(n / b)
            q1, q2, q3 = quartiles(ratios)
            print(
                f"| {rig} | {loops[0]} / {loops[1]} | {statistics.median(new_cpu):.3f} | "
                f"{statistics.median(base_cpu):.3f} | {q2:.3f} | {q1:.3f}-{q3:.3f} |",
                flush=True,
            )
    finally:
        new.close()
        base.close()
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
