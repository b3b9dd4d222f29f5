"""The README's first run, timed: single PAM, PI, 30 s of steps, lockstep over DDS.

    .venv/bin/python bench/main_job.py [--runs 1] [--domain-id 80]

Runs `pam-run config/single_pam.yaml --controller pid --scenario steps --duration 30` (one process
per node, the recorder beside) `--runs` times and prints a Markdown table: the whole command's wall
time, the graph's (metrics.json `run.wall_time_s`) and its real-time factor, ticks and messages
recorded, the tracking RMSE, the controllers' share of the ticks, and the peak resident memory of
the largest process of the command (getrusage of the waited-for children, as `/usr/bin/time -v`
reports it). Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = ("config/single_pam.yaml", "--controller", "pid", "--scenario", "steps", "--duration", "30")


def one_run(domain: int) -> dict[str, float]:
    """One pam-run of the main job: its figures."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "pam_tools.run.cli", *COMMAND, "--out", str(out), "--quiet"]
        started = time.perf_counter()
        subprocess.run([*command, "--domain-id", str(domain)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - started
        metrics = json.loads((out / "metrics.json").read_text())
    run = metrics["run"]
    return {
        "command_s": wall,
        "graph_s": run["wall_time_s"],
        "real_time_factor": run["real_time_factor"],
        "ticks": run["message_counts"]["/pam/state"],
        "messages": sum(run["message_counts"].values()),
        "rmse_m": metrics["tracking"]["rmse"],
        "controlled_pct": metrics["control"]["controlled_pct"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,  # so far, all runs
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--domain-id", type=int, default=80)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"`pam-run {' '.join(COMMAND)} --out DIR`, {args.runs} run(s)\n")
    print(
        "| run | command wall (s) | graph wall (s) | x real time | ticks | messages recorded | RMSE (mm) "
        "| controlled (% of ticks) | peak RSS, largest process (MB) |\n|---|---|---|---|---|---|---|---|---|"
    )
    for i in range(args.runs):
        f = one_run(args.domain_id)
        print(
            f"| {i + 1} | {f['command_s']:.1f} | {f['graph_s']:.1f} | {f['real_time_factor']:.2f} | {f['ticks']:.0f} | "
            f"{f['messages']:.0f} | {f['rmse_m'] * 1e3:.3f} | {f['controlled_pct']:.2f} | {f['peak_rss_mb']:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
