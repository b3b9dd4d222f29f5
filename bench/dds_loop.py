"""Closed loop over DDS, separate processes (plant_sim, regulator, reference, controller, recorder).

    .venv/bin/python bench/dds_loop.py [--periods 4000] [--seconds 10]

Lockstep: control periods per wall second per rig (the three-hop loop: plant -> controller ->
regulator -> plant). Realtime on the single PAM at 100, 500 and 1000 Hz: achieved rate,
period jitter (p50/p99/max of |dt - T|), missed deadlines (a state more than 1.5 T after the
previous one), and sensor-to-command latency: from the plant's state stamp (sample time) to
the setpoint's arrival at the regulator, as the regulator reports it on /diagnostics once a
second (p50: median of the reports; p99: the worst report's).
CPU is user+sys of all processes of the run per wall second. Variants: one process per node
(default), the rig side grouped (`--group`), realtime: plant and regulator fused (`--fused`),
shared-memory transport (`--transport shm`), SCHED_FIFO (`--rt-priority 50`, where permitted).
Figures, not pass/fail.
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
from pam_tools.bag import read_topics

ROOT = Path(__file__).resolve().parents[1]
LOCKSTEP_RIGS = (
    ("single_pam", 100.0),
    ("single_pam_horizontal", 500.0),
    ("ankle", 50.0),
    ("dual_pam_arm", 100.0),
    ("cylinder_force", 1000.0),
)


def pam_run(rig: str, out: Path, seconds: float, domain: int, *extra: str) -> tuple[float, float]:
    """(wall s of the graph, CPU s of all its processes)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.monotonic()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.run",
            str(ROOT / "config" / f"{rig}.yaml"),
            "--duration",
            str(seconds),
            "--out",
            str(out),
            "--domain-id",
            str(domain),
            "--quiet",
            *extra,
        ],
        check=True,
    )
    wall = time.monotonic() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


GROUP = ("--group", "plant,regulator,reference")  # the rig side as one process (pam_tools.compose)
FUSED = ("--fused",)  # the rig side as one process, plant and regulator wired directly (pam_sim.rig_side_node)
SHM = ("--transport", "shm")  # Fast DDS shared memory + UDP instead of the default UDP only


def lockstep_table(periods: int, domain: int) -> None:
    import json

    print("| rig | rate (Hz) | processes | ticks | graph wall (s) | periods per wall s | sim s per wall s |")
    print("|---|---|---|---|---|---|---|")
    for rig, rate in LOCKSTEP_RIGS:
        variants = [("5 (one per node)", ()), ("3 (rig side grouped)", GROUP)]
        if rig == "single_pam":
            variants.append(("5, shared memory", SHM))
        for label, extra in variants:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "run"
                pam_run(rig, out, periods / rate, domain, *extra)  # the same number of periods on every rig
                metrics = json.loads((out / "metrics.json").read_text())["run"]
                ticks = metrics["message_counts"]["/pam/state"]
                loop_wall = _loop_wall(out)
                print(
                    f"| {rig} | {rate:g} | {label} | {ticks} | {loop_wall:.2f} | {ticks / loop_wall:.0f} | "
                    f"{metrics['sim_time_s'] / loop_wall:.2f} |"
                )


def _loop_wall(out: Path) -> float:
    """Wall time between the plant's 'graph ready' and 'run complete' log lines."""
    stamps = []
    log = out / "logs" / "plant_sim.log"
    for line in (log if log.exists() else out / "logs" / "rig_host.log").read_text().splitlines():
        if "graph ready" in line or "run complete:" in line:
            stamps.append(float(line.split("[")[2].split("]")[0]))
    return stamps[-1] - stamps[0]


def realtime_table(seconds: float, domain: int) -> None:
    print(
        "| rate (Hz) | processes | achieved (Hz) | jitter p50 / p99 / max (ms) | missed | latency p50 / p99 (ms) "
        "| CPU (cores) |"
    )
    print("|---|---|---|---|---|---|---|")
    fifo = ("--rt-priority", "50")  # SCHED_FIFO for plant, regulator, controller (skipped where not permitted)
    permitted = subprocess.run(["chrt", "--fifo", "50", "true"], capture_output=True, check=False).returncode == 0
    variants = (
        ("5", ()),
        ("3 grouped", GROUP),
        ("3, plant + regulator fused", FUSED),
        ("5, shared memory", SHM),
        *((("5, SCHED_FIFO 50", fifo),) if permitted else ()),
    )
    for rate, (label, extra) in [(r, v) for r in (100.0, 500.0, 1000.0) for v in variants]:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            wall, cpu = pam_run(
                "single_pam",
                out,
                seconds,
                domain,
                "--mode",
                "realtime",
                "--set",
                f"rig.timing.control_rate_hz={rate}",
                *extra,
            )
            f = realtime_figures(out, rate)
            print(
                f"| {rate:g} | {label} | {f['achieved_hz']:.0f} | {f['jitter_p50_ms']:.3f} / "
                f"{f['jitter_p99_ms']:.3f} / {f['jitter_max_ms']:.2f} | {f['missed']} of {f['periods']} "
                f"({f['missed_pct']:.2f} %) | {f['latency_p50_ms']:.2f} / {f['latency_p99_ms']:.2f} | "
                f"{cpu / wall:.2f} |"
            )


def realtime_figures(out: Path, rate: float) -> dict[str, float]:
    """A realtime run's figures from its bag: achieved rate, jitter, missed deadlines, latency."""
    data = read_topics(out / "bag", ["/pam/state", "/diagnostics"])
    states = np.array([messages.stamp_ns(m.header.stamp) for m in data["/pam/state"].messages]) / 1e9
    period = 1.0 / rate
    dt = np.diff(states)
    jitter = np.abs(dt - period) * 1e3
    missed = int(np.sum(dt > 1.5 * period))
    reports = [
        {kv.key: kv.value for kv in s.values}
        for a in data["/diagnostics"].messages
        for s in a.status
        if s.name == "regulator"
    ]
    reports = [r for r in reports if "latency_ms_p50" in r]
    return {
        "achieved_hz": 1.0 / float(np.mean(dt)),
        "jitter_p50_ms": float(np.percentile(jitter, 50)),
        "jitter_p99_ms": float(np.percentile(jitter, 99)),
        "jitter_max_ms": float(jitter.max()),
        "missed": missed,
        "periods": len(dt),
        "missed_pct": 100 * missed / len(dt),
        "latency_p50_ms": float(np.median([float(r["latency_ms_p50"]) for r in reports])),  # of the 1 s reports
        "latency_p99_ms": max(float(r["latency_ms_p99"]) for r in reports),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=4000, help="lockstep: control periods per run")
    parser.add_argument("--seconds", type=float, default=10.0, help="realtime: wall s per run")
    parser.add_argument("--domain-id", type=int, default=77)
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()}"
        f" cores, Python {platform.python_version()}, Fast DDS, data loop + SingleThreadedExecutor per process"
        " (pam_ros.data_loop)"
    )
    print("\nLockstep (deterministic), the three-hop loop over DDS:")
    lockstep_table(args.periods, args.domain_id)
    print("\nRealtime, single PAM, wall clock:")
    realtime_table(args.seconds, args.domain_id)


if __name__ == "__main__":
    main()
