"""Campaign throughput per rig: runs per minute on a Dask LocalCluster of 1 and 2 workers.

    .venv/bin/python bench/campaign_throughput.py [--runs 100] [--duration S] [--workers 1,2] [--rigs a,b]
        [--kernels python,numba]

Each rig's campaign is `--runs` seeded Monte-Carlo runs of its default law and scenario
(every plant parameter uniform in +-20 %, independently), `--duration` simulated seconds
each (default: the rig's default duration). The cluster is started before the clock
starts; the time is from the first submit to the last row. Also reports the CPU time per
run measured inside the workers, which gives the throughput of an idle core (and of a
cluster: N cores give about N x that, less the scheduler's cost per task, which the last
line measures with no-op tasks). Each kernel path (`pam_control.compiled`: PAM_KERNEL, set
before the cluster's workers start) gets its own clusters. Figures, not a pass/fail.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from pam_control.compiled import KERNEL_ENV
from pam_tools.campaign.engine import DaskEngine
from pam_tools.campaign.expand import expand
from pam_tools.campaign.run import execute
from pam_tools.campaign.schema import load_campaign

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")
CONFIG = Path(__file__).resolve().parents[1] / "config"


def timed_execute(run, rig_parameters):
    """A campaign row and the CPU seconds it took in the worker."""
    started = time.process_time()
    row = execute(run, rig_parameters)
    return row, time.process_time() - started


def noop(value):
    return value


def scheduler_cost(tasks: int = 500) -> float:
    """Wall seconds per no-op task through a LocalCluster of one worker (submit to result)."""
    engine = DaskEngine(workers=1)
    try:
        engine.client.run(noop, 0)
        started = time.perf_counter()
        futures = [engine.submit(noop, i) for i in range(tasks)]
        for future in engine.as_completed(futures):
            future.result()
        return (time.perf_counter() - started) / tasks
    finally:
        engine.close()


def campaign_file(directory: Path, rig: str, runs: int, duration: float | None) -> Path:
    entry: dict = {"file": str(CONFIG / f"{rig}.yaml")}
    if duration:
        entry["duration_s"] = duration
    spread = {
        "mode": "relative",
        "distribution": "uniform",
        "low": -0.2,
        "high": 0.2,
        "exclude": ["*table*", "gravity*", "disturbance*", "joint_coulomb_velocity*"],
    }
    body = {
        "name": f"throughput_{rig}",
        "seed": 1,
        "rigs": {rig: entry},
        "cases": {"spread": {"samples": runs, "perturb": {"plant.params.**": spread}}},
    }
    path = directory / f"{rig}.yaml"
    path.write_text(yaml.safe_dump({"campaign": body}))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--duration", type=float, help="simulated s per run (default: the rig's)")
    parser.add_argument("--workers", default="1,2", help="worker counts to try, comma-separated")
    parser.add_argument("--rigs", default=",".join(RIGS))
    parser.add_argument("--kernels", default="python,numba", help="kernel paths to try (python, numba)")
    args = parser.parse_args()
    counts = [int(n) for n in args.workers.split(",")]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at start; {args.runs} runs per rig"
    )
    print(
        "| rig | kernel path | sim s per run | workers | wall (s) | runs/min | runs/min per worker "
        "| CPU s per run (median) | runs/min per idle core (from CPU) | errors |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for rig in args.rigs.split(","):
            campaign = load_campaign(campaign_file(Path(tmp), rig, args.runs, args.duration))
            runs = expand(campaign)
            params = campaign.rig_parameters[rig]
            for kernel in args.kernels.split(","):
                os.environ[KERNEL_ENV] = kernel  # read by each worker's models and laws
                execute(runs[0], params)  # builds cached artefacts (CFTOC tables, numba kernels) first
                for workers in counts:
                    engine = DaskEngine(workers=workers)
                    try:
                        engine.client.run(execute, runs[0], params)  # warm every worker (imports, caches)
                        started = time.perf_counter()
                        futures = [engine.submit(timed_execute, run, params) for run in runs]
                        results = [f.result() for f in engine.as_completed(futures)]
                        wall = time.perf_counter() - started
                    finally:
                        engine.close()
                    cpu = statistics.median(c for _, c in results)
                    errors = sum(row["status"] == "error" for row, _ in results)
                    rate = len(runs) / wall * 60.0
                    print(
                        f"| {rig} | {kernel} | {runs[0].duration_s:g} | {workers} | {wall:.1f} | {rate:.0f} | "
                        f"{rate / workers:.0f} | {cpu:.3f} | {60.0 / cpu:.0f} | {errors} |",
                        flush=True,
                    )
    print(
        f"\nscheduler: {scheduler_cost() * 1e3:.1f} ms wall per no-op task (500 tasks, 1 worker); "
        f"load average {os.getloadavg()[0]:.1f} at the end"
    )


if __name__ == "__main__":
    main()
