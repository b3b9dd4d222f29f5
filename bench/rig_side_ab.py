"""Realtime A/B of the rig side: 5 processes vs `--group` vs `--fused` (plant + regulator wired directly).

    .venv/bin/python bench/rig_side_ab.py [--runs 3] [--seconds 6] [--base DIR] [--transports] [--no-fifo | --fifo-only]

Cases: single PAM at 500 Hz and 1 kHz, the cylinder at 1 kHz (its own rate), each variant with and
without `--rt-priority 50` (SCHED_FIFO, where permitted). Runs are interleaved (round after round,
every case and variant once per round), so that the load of a shared machine falls on all of them
alike; the load average is printed per round. `--base DIR`: also the 5-process graph of another
tree (e.g. `git -C /work/main archive main | tar -x -C DIR`), run with PYTHONPATH=DIR, to show the
refactor of plant and regulator costs nothing. `--transports`: also the 5-process graph with each transport named
(`--transport shm` and `--transport udp`, pam_tools.run.transport; the default `auto` is one of them). Per case and
variant: medians over the runs of missed deadlines (a state more than 1.5 periods after the
previous one, as the plant counts them; a base tree whose plant does not count them: the bag's gaps, which
also count the states its recorder lost), achieved rate, latency
p50 / p99 (sensor stamp to setpoint arrival at the regulator, `bench/dds_loop.py`) and CPU (cores:
user + sys of every process of the run per wall second). Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dds_loop import realtime_figures

ROOT = Path(__file__).resolve().parents[1]
CASES = (("single_pam", 500.0), ("single_pam", 1000.0), ("cylinder_force", 1000.0))
LAYOUTS = (
    ("5 processes", ()),
    ("--group", ("--group", "plant,regulator,reference")),
    ("--fused", ("--fused",)),
)
FIFO = ("--rt-priority", "50")


def run_once(tree: Path, rig: str, rate: float, seconds: float, domain: int, extra: tuple[str, ...]) -> dict:
    """One realtime pam-run of `tree`'s code; its figures plus CPU in cores."""
    env = {**os.environ, "PYTHONPATH": str(tree), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.monotonic()
        command = [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(tree / "config" / f"{rig}.yaml"),
            "--mode",
            "realtime",
        ]
        command += ["--duration", str(seconds), "--out", str(out), "--domain-id", str(domain), "--quiet"]
        command += ["--set", f"rig.timing.control_rate_hz={rate}", *extra]
        subprocess.run(command, cwd=tree, env=env, check=True)
        wall = time.monotonic() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        figures = realtime_figures(out, rate)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {**figures, "cores": cpu / wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--domain-id", type=int, default=77)
    parser.add_argument("--base", type=Path, help="another tree: its 5-process graph as one more variant")
    parser.add_argument("--no-fifo", action="store_true", help="skip the SCHED_FIFO variants")
    parser.add_argument("--fifo-only", action="store_true", help="only the SCHED_FIFO variants")
    parser.add_argument("--cases", default="", help="e.g. single_pam@500,cylinder_force@1000 (default: all three)")
    parser.add_argument(
        "--transports", action="store_true", help="also the 5-process graph with --transport shm and with udp"
    )
    args = parser.parse_args()
    cases = CASES
    if args.cases:
        cases = tuple((c.split("@")[0], float(c.split("@")[1])) for c in args.cases.split(","))
    permitted = subprocess.run(["chrt", "--fifo", "50", "true"], capture_output=True, check=False).returncode == 0
    fifo = [False] if args.no_fifo or not permitted else [True] if args.fifo_only else [False, True]
    variants = [(ROOT, label, extra) for label, extra in LAYOUTS]
    if args.transports:
        variants[1:1] = [
            (ROOT, "5 processes, shared memory + UDP", ("--transport", "shm")),
            (ROOT, "5 processes, UDP alone", ("--transport", "udp")),
        ]
    if args.base is not None:
        variants.insert(0, (args.base.resolve(), "5 processes (base tree)", ()))
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    results: dict[tuple[str, float, str], list[dict]] = {}
    for round_ in range(args.runs):
        print(f"round {round_ + 1}/{args.runs}: load average {os.getloadavg()[0]:.2f}", flush=True)
        for rig, rate in cases:
            for tree, label, extra in variants:
                for rt in fifo:
                    name = label + (", FIFO 50" if rt else "")
                    f = run_once(tree, rig, rate, args.seconds, args.domain_id, (*extra, *(FIFO if rt else ())))
                    results.setdefault((rig, rate, name), []).append(f)
                    print(
                        f"  {rig} {rate:g} Hz {name}: missed {f['missed_pct']:.2f} %, {f['achieved_hz']:.0f} Hz, "
                        f"latency {f['latency_p50_ms']:.2f} / {f['latency_p99_ms']:.2f} ms, {f['cores']:.2f} cores, "
                        f"bag lost {f['lost_states']} states",
                        flush=True,
                    )
    print(f"load average at the end {os.getloadavg()[0]:.2f}\n")
    print(f"medians of {args.runs} runs of {args.seconds:g} s each (min-max of missed in brackets)\n")
    print("| rig | rate (Hz) | variant | missed (%) | achieved (Hz) | latency p50 / p99 (ms) | CPU (cores) |")
    print("|---|---|---|---|---|---|---|")
    for (rig, rate, name), runs in results.items():
        missed = [r["missed_pct"] for r in runs]

        def med(key: str, runs: list[dict] = runs) -> float:
            return statistics.median(r[key] for r in runs)

        print(
            f"| {rig} | {rate:g} | {name} | {statistics.median(missed):.2f} ({min(missed):.2f}-{max(missed):.2f}) | "
            f"{med('achieved_hz'):.0f} | {med('latency_p50_ms'):.2f} / {med('latency_p99_ms'):.2f} | "
            f"{med('cores'):.2f} |"
        )


if __name__ == "__main__":
    main()
