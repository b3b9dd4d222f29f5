"""Closed loop over DDS, separate processes (plant_sim, regulator, reference, controller, recorder).

    .venv/bin/python bench/dds_loop.py [--periods 4000] [--seconds 10] [--executor split,events] [--short]

Lockstep: control periods per wall second per rig (the three-hop loop: plant -> controller ->
regulator -> plant). Realtime on the single PAM at 100, 500 and 1000 Hz: achieved rate,
period jitter (p50/p99/max of |dt - T|), missed deadlines (a state more than 1.5 T after the
previous one), and sensor-to-command latency: from the plant's state stamp (sample time) to
the setpoint's arrival at the regulator, as the regulator reports it on /diagnostics once a
second (p50: median of the reports; p99: the worst report's).
CPU is user+sys of all processes of the run per wall second. Variants: one process per node
(default), the rig side grouped (`--group`), realtime: plant and regulator fused (`--fused`),
shared memory + UDP (`--transport shm`; the default is UDP alone), SCHED_FIFO (`--rt-priority 50`, where permitted).
`--executor` names the spinners to compare (`pam_ros.runner.EXECUTORS`, passed to every node as
`$PAM_EXECUTOR`), interleaved run by run; `--short` is the A/B in a few minutes: single PAM and
cylinder in lockstep, 500 Hz and 1 kHz realtime, one process per node only, `--repeats` runs of
each (default 3). Lockstep rows also give the CPU of all processes per period. Figures, not
pass/fail.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pam_interfaces import messages
from pam_ros.runner import EXECUTORS
from pam_tools.bags.bag import read_topics
from pam_tools.run.progress import read_loop_timing

ROOT = Path(__file__).resolve().parents[1]
LOCKSTEP_RIGS = (
    ("single_pam", 100.0),
    ("single_pam_horizontal", 500.0),
    ("ankle", 50.0),
    ("dual_pam_arm", 100.0),
    ("cylinder_force", 1000.0),
)


def pam_run(
    rig: str, out: Path, seconds: float, domain: int, *extra: str, executor: str = "split"
) -> tuple[float, float]:
    """(wall s of the graph, CPU s of all its processes); every node spins on `executor`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.monotonic()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(ROOT / "config" / f"{rig}.yaml"),
            "--duration",
            str(seconds),
            "--out",
            str(out),
            "--domain-id",
            str(domain),
            "--quiet",
            "--min-controlled",  # a figure, not a verdict: a run the watchdog held is measured too
            "0",
            *extra,
        ],
        check=True,
        env={**os.environ, "PAM_EXECUTOR": executor},
    )
    wall = time.monotonic() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


GROUP = ("--group", "plant,regulator,reference")  # the rig side as one process (pam_tools.run.compose)
FUSED = ("--fused",)  # the rig side as one process, plant and regulator wired directly (pam_sim.rig_side_node)
SHM = ("--transport", "shm")  # shared memory + UDP instead of the default UDP alone (pam_tools.run.transport)


def lockstep_table(periods: int, domain: int, executors: list[str], short: bool, repeats: int) -> None:
    import json

    print(
        "| rig | rate (Hz) | processes | executor | ticks | graph wall (s) | periods per wall s | sim s per wall s "
        "| CPU per period (us, whole command) | load | goal 600 periods/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rigs = [r for r in LOCKSTEP_RIGS if not short or r[0] in ("single_pam", "cylinder_force")]
    for rig, rate in rigs:
        variants = [("5 (one per node)", ())]
        if not short:
            variants.append(("3 (rig side grouped)", GROUP))
            if rig == "single_pam":
                variants.append(("5, shared memory", SHM))
        for (label, extra), _, executor in [(v, i, e) for v in variants for i in range(repeats) for e in executors]:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "run"
                _, cpu = pam_run(rig, out, periods / rate, domain, *extra, executor=executor)  # same periods per rig
                metrics = json.loads((out / "metrics.json").read_text())["run"]
                ticks = metrics["message_counts"]["/pam/state"]
                loop_wall = _loop_wall(out)
                print(
                    f"| {rig} | {rate:g} | {label} | {executor} | {ticks} | {loop_wall:.2f} | "
                    f"{ticks / loop_wall:.0f} | {metrics['sim_time_s'] / loop_wall:.2f} | {cpu / ticks * 1e6:.0f} | "
                    f"{os.getloadavg()[0]:.1f} | {goal_lockstep(ticks / loop_wall)} |",
                    flush=True,
                )


def _loop_wall(out: Path) -> float:
    """Wall time between the plant's 'graph ready' and 'run complete' log lines."""
    stamps = []
    log = out / "logs" / "plant_sim.log"
    for line in (log if log.exists() else out / "logs" / "rig_host.log").read_text().splitlines():
        if "graph ready" in line or "run complete:" in line:
            stamps.append(float(line.split("[")[2].split("]")[0]))
    return stamps[-1] - stamps[0]


def realtime_table(seconds: float, domain: int, executors: list[str], short: bool, repeats: int) -> None:
    print(
        "| rate (Hz) | processes | executor | achieved (Hz) | jitter p50 / p99 / max (ms) | missed "
        "| latency p50 / p99 (ms) | CPU (cores) | load | goal (500 Hz and up: < 0.1 % missed, p99 < 1 ms) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    fifo = ("--rt-priority", "50")  # SCHED_FIFO for plant, regulator, controller (skipped where not permitted)
    permitted = subprocess.run(["chrt", "--fifo", "50", "true"], capture_output=True, check=False).returncode == 0
    variants = (
        ("5", ()),
        ("3 grouped", GROUP),
        ("3, plant + regulator fused", FUSED),
        ("5, shared memory", SHM),
        *((("5, SCHED_FIFO 50", fifo),) if permitted else ()),
    )
    rates = (500.0, 1000.0) if short else (100.0, 500.0, 1000.0)
    if short:
        variants = variants[:1]
    runs = [(r, v, e) for r in rates for v in variants for _ in range(repeats) for e in executors]
    for rate, (label, extra), executor in runs:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            wall, cpu = pam_run(
                "single_pam",
                out,
                seconds,
                domain,
                "--mode",
                "realtime",
                "--no-rate-check",  # its pair would count in this run's CPU and wall
                "--set",
                f"rig.timing.control_rate_hz={rate}",
                *extra,
                executor=executor,
            )
            f = realtime_figures(out, rate)
            print(
                f"| {rate:g} | {label} | {executor} | {f['achieved_hz']:.0f} | {f['jitter_p50_ms']:.3f} / "
                f"{f['jitter_p99_ms']:.3f} / {f['jitter_max_ms']:.2f} | {f['missed']} of {f['periods']} "
                f"({f['missed_pct']:.2f} %) | {f['latency_p50_ms']:.2f} / {f['latency_p99_ms']:.2f} | "
                f"{cpu / wall:.2f} | {os.getloadavg()[0]:.1f} | {goal_realtime(rate, f)} |",
                flush=True,
            )


LOCKSTEP_GOAL = 600.0  # periods per wall s on every rig: the lockstep goal
REALTIME_GOAL_MISSED_PCT = 0.1  # at 500 Hz and 1 kHz: the realtime goal
REALTIME_GOAL_P99_MS = 1.0  # sensor-to-command latency


def goal_lockstep(periods_per_s: float) -> str:
    """The lockstep goal (LOCKSTEP_GOAL), met or short by how much."""
    if periods_per_s >= LOCKSTEP_GOAL:
        return "met"
    return f"short by {100 * (1 - periods_per_s / LOCKSTEP_GOAL):.0f} %"


def goal_realtime(rate: float, f: dict[str, float]) -> str:
    """The realtime goal (500 Hz and 1 kHz: missed share and p99 latency), met or missed by how many times."""
    if rate < 500.0:
        return "-"
    gaps = []
    if f["missed_pct"] >= REALTIME_GOAL_MISSED_PCT:
        gaps.append(f"missed {f['missed_pct'] / REALTIME_GOAL_MISSED_PCT:.0f}x the allowed 0.1 %")
    if f["latency_p99_ms"] >= REALTIME_GOAL_P99_MS:
        gaps.append(f"p99 {f['latency_p99_ms'] / REALTIME_GOAL_P99_MS:.1f}x 1 ms")
    return "; ".join(gaps) or "met"


def realtime_figures(out: Path, rate: float) -> dict[str, float]:
    """A realtime run's figures from its bag: achieved rate, jitter, missed deadlines (the plant's own
    count, `pam_tools.run.progress.read_loop_timing`: the bag's gaps also count what the recorder lost),
    states the bag lost, latency."""
    stamps_ns = [
        messages.stamp_ns(m.header.stamp) for m in read_topics(out / "bag", ["/pam/state"])["/pam/state"].messages
    ]
    timing = read_loop_timing(out / "bag", "/pam", 1.0 / rate)
    jitter = np.abs(np.diff(np.array(stamps_ns) / 1e9) - 1.0 / rate) * 1e3  # ms, between recorded states
    return {
        "achieved_hz": timing.achieved_hz,
        "jitter_p50_ms": float(np.percentile(jitter, 50)),
        "jitter_p99_ms": float(np.percentile(jitter, 99)),
        "jitter_max_ms": float(jitter.max()),
        "missed": timing.missed,
        "periods": timing.intervals,
        "missed_pct": timing.missed_pct,
        "lost_states": timing.lost_states,
        "latency_p50_ms": timing.latency_ms_p50,  # the median of the regulator's 1 s reports
        "latency_p99_ms": timing.latency_ms_p99,  # the worst report's
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=4000, help="lockstep: control periods per run")
    parser.add_argument("--seconds", type=float, default=10.0, help="realtime: wall s per run")
    parser.add_argument("--domain-id", type=int, default=77)
    parser.add_argument("--executor", default=EXECUTORS[0], help="comma-separated: events, split, single_threaded")
    parser.add_argument("--short", action="store_true", help="the few-minute A/B (see above)")
    parser.add_argument("--repeats", type=int, default=None, help="runs per row (default 1; --short: 3)")
    parser.add_argument("--only", choices=("lockstep", "realtime"), default=None)
    args = parser.parse_args()
    executors = args.executor.split(",")
    if unknown := [e for e in executors if e not in EXECUTORS]:
        parser.error(f"--executor: {unknown[0]!r} is not one of {', '.join(EXECUTORS)}")
    repeats = args.repeats or (3 if args.short else 1)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()}"
        f" cores, Python {platform.python_version()}, Fast DDS, executors {', '.join(executors)} (pam_ros.runner)"
    )
    if args.only != "realtime":
        print("\nLockstep (deterministic), the three-hop loop over DDS:")
        lockstep_table(args.periods, args.domain_id, executors, args.short, repeats)
    if args.only != "lockstep":
        print("\nRealtime, single PAM, wall clock:")
        realtime_table(args.seconds, args.domain_id, executors, args.short, repeats)


if __name__ == "__main__":
    main()
