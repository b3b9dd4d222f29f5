"""Start-up: from `pam-run`'s start to the first tick and to the first controlled pressure.

    .venv/bin/python bench/startup.py [--runs 3] [--domain-id 81]

Runs the single PAM's default law and scenario for 3 s, `--runs` times each way, interleaved:
- lockstep (one process per node): pam-run's start to the plant's "graph ready" log line (its
  first tick follows at once), and to the end of the whole command;
- realtime, the one-process loop (`--stall-limit 1`, so that a loaded machine's late tick is
  counted rather than ended by the guard): pam-run's start to tick 0 (the loop's "graph ready"
  line, which also says how long after its own process start and its first node), metrics.json's
  `first_state_from_launch_wall_s` and `startup_from_launch_wall_s` (pam-run starting the nodes
  to the first state and to the first controlled pressure in the bag).
Prints one Markdown row per way: medians over the runs, min-max in brackets. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WAYS = {
    "lockstep, one process per node": ("--mode", "lockstep"),
    "realtime, one-process loop": ("--mode", "realtime", "--stall-limit", "1"),
}
READY_LOG = {"lockstep": "plant_sim.log", "realtime": "rig_loop.log"}
STAMP = re.compile(r"^\[\w+\] \[(?P<stamp>[0-9.]+)\]")
LOOP_READY = re.compile(r"tick 0 (?P<process>[0-9.]+) s after the process started, (?P<nodes>[0-9.]+) s after")


def ready_line(log: Path) -> tuple[float, str]:
    """The wall time (s since the epoch) and text of a log's "graph ready" line."""
    for line in log.read_text(errors="replace").splitlines():
        if "graph ready" in line and (m := STAMP.match(line)):
            return float(m["stamp"]), line
    raise SystemExit(f"startup: no 'graph ready' line in {log}")


def one_run(extra: tuple[str, ...], domain: int) -> dict[str, float]:
    """One 3 s run: its start-up figures (NaN where the way has none)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "pam_tools.run.cli", "config/single_pam.yaml", "--duration", "3"]
        command += [*extra, "--out", str(out), "--quiet", "--min-controlled", "0", "--domain-id", str(domain)]
        started = time.time()
        subprocess.run(command, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        ended = time.time()
        mode = extra[1]
        ready, text = ready_line(out / "logs" / READY_LOG[mode])
        control = json.loads((out / "metrics.json").read_text())["control"]
    loop = LOOP_READY.search(text)
    return {
        "ready_s": ready - started,
        "command_s": ended - started,
        "loop_process_s": float(loop["process"]) if loop else float("nan"),
        "loop_nodes_s": float(loop["nodes"]) if loop else float("nan"),
        "first_state_s": control["first_state_from_launch_wall_s"] or float("nan"),
        "first_controlled_s": control["startup_from_launch_wall_s"] or float("nan"),
    }


def cell(values: list[float]) -> str:
    values = [v for v in values if not math.isnan(v)]  # NaN: the way has no such figure
    if not values:
        return "-"
    return f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--domain-id", type=int, default=81)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    results: dict[str, list[dict[str, float]]] = {way: [] for way in WAYS}
    for _ in range(args.runs):
        for way, extra in WAYS.items():
            results[way].append(one_run(extra, args.domain_id))
    print(
        f"`pam-run config/single_pam.yaml --duration 3` (pid, steps), {args.runs} runs each way, interleaved; "
        "seconds from pam-run's start unless said, median (min-max)\n"
    )
    print(
        "| way | to the first tick (graph ready) | loop process start to tick 0 | loop's first node to tick 0 "
        "| nodes started to the first state | nodes started to the first controlled pressure | whole command |"
    )
    print("|---|---|---|---|---|---|---|")
    keys = ("ready_s", "loop_process_s", "loop_nodes_s", "first_state_s", "first_controlled_s", "command_s")
    for way, runs in results.items():
        print(f"| {way} | " + " | ".join(cell([r[k] for r in runs]) for k in keys) + " |")


if __name__ == "__main__":
    main()
