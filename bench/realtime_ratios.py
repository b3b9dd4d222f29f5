"""Every realtime figure as a ratio to bare rclpy, measured in the same run.

    .venv/bin/python bench/realtime_ratios.py [--rates 100,500,1000] [--seconds 6] [--repeats 1] [--domain-id 36]

Per rate: the bare rclpy echo pair (pam_tools.run.rate_check, EventsExecutor, the floor of
bench/rclpy_floor.py), then the realtime graph (`pam-run --mode realtime`, one process per
node) of the single PAM and of the cylinder at that rate, interleaved, so that all three
share the machine's load of that minute. Graph CPU is steady state: user + sys of every node
process (from /proc) between 1 s after the plant's "graph ready" and 1 s before its end,
divided by the states the plant published in that window; the pair's is both processes'
CPU per ping over its counted window. The ratio is graph CPU per period / pair CPU per period
(pam_tools.run.rate_check.GRAPH_TO_PAIR_CPU_RATIO is their median). Missed deadlines and latency
are pam-run's own summary figures (pam_tools.run.progress.read_loop_timing). Last line: the
misses at the highest rate where the bare pair stays under 30 % of the cores. Figures, not
pass/fail; the load average is printed with every row.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pam_tools.run.plan import ros_environment
from pam_tools.run.progress import read_loop_timing
from pam_tools.run.rate_check import available_cores, measure_pair

ROOT = Path(__file__).resolve().parents[1]
RIGS = ("single_pam", "cylinder_force")
CLK_TCK = os.sysconf("SC_CLK_TCK")
MARGIN_S = 1.0  # steady-state window starts this long after "graph ready" and ends this long before the end


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (its children's children too), from /proc/<pid>/task/*/children."""
    found: list[int] = []
    todo = [pid]
    while todo:
        current = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{current}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                children = Path(f"/proc/{current}/task/{task}/children").read_text().split()
            except OSError:
                continue
            for child in map(int, children):
                found.append(child)
                todo.append(child)
    return found


def cpu_s(pids: list[int]) -> float:
    """user + sys of `pids` so far (processes that have ended count 0)."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of stat)
    return total / CLK_TCK


def graph_ready(out: Path) -> bool:
    log = out / "logs" / "plant_sim.log"
    return log.exists() and "graph ready" in log.read_text(errors="replace")


def graph_row(rig: str, rate: float, seconds: float, domain: int) -> dict[str, float]:
    """One realtime pam-run of `rig` at `rate`: steady-state CPU per period, misses, latency."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "pam_tools.run.cli",
                str(ROOT / "config" / f"{rig}.yaml"),
                "--mode",
                "realtime",
                "--set",
                f"rig.timing.control_rate_hz={rate}",
                "--duration",
                str(seconds + 2 * MARGIN_S),
                "--out",
                str(out),
                "--domain-id",
                str(domain),
                "--quiet",
                "--no-rate-check",
                "--min-controlled",  # a figure, not a verdict: a run the watchdog held is measured too
                "0",
            ],
            stdin=subprocess.DEVNULL,
        )
        give_up = time.monotonic() + 120.0
        while not graph_ready(out) and run.poll() is None and time.monotonic() < give_up:
            time.sleep(0.05)
        time.sleep(MARGIN_S)
        pids = descendants(run.pid)
        cpu0, wall0, t0_ns = cpu_s(pids), time.monotonic(), time.time_ns()
        time.sleep(seconds)
        cpu1, wall1, t1_ns = cpu_s(pids), time.monotonic(), time.time_ns()
        if run.wait(timeout=120) != 0:
            raise SystemExit(f"pam-run {rig} at {rate:g} Hz failed (exit {run.returncode})")
        timing = read_loop_timing(out / "bag", "/pam", 1.0 / rate)
        from pam_interfaces import messages
        from pam_tools.bags.bag import read_topics

        states = read_topics(out / "bag", ["/pam/state"])["/pam/state"].messages
        in_window = sum(t0_ns <= messages.stamp_ns(m.header.stamp) < t1_ns for m in states)
        cpu = cpu1 - cpu0
        return {
            "cores": cpu / (wall1 - wall0),
            "cpu_per_period_s": cpu / max(in_window, 1),
            "processes": len(pids),
            "missed_pct": timing.missed_pct,
            "missed": timing.missed,
            "intervals": timing.intervals,
            "achieved_hz": timing.achieved_hz,
            "lat_p50": timing.latency_ms_p50,
            "lat_p99": timing.latency_ms_p99,
            "lat_max": timing.latency_ms_max,
        }


def load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", default="100,500,1000", help="Hz, comma separated")
    parser.add_argument("--seconds", type=float, default=6.0, help="counted window per measurement")
    parser.add_argument("--repeats", type=int, default=1, help="rounds over the rates (rows per round)")
    parser.add_argument("--domain-id", type=int, default=36)
    args = parser.parse_args()
    env = ros_environment(args.domain_id)  # as pam-run's nodes (its default transport)
    cores = available_cores()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {cores} cores, Python {platform.python_version()}; {args.seconds:g} s counted per row")
    print(
        "\n| rate Hz | rig | ratio graph / pair CPU per period | graph CPU per period (us) | pair CPU per period (us) "
        "| graph cores | pair cores | missed deadlines | latency p50 / p99 / worst (ms) | load avg 1/5/15 |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    ratios: list[float] = []
    pair_share: dict[float, float] = {}
    misses: dict[float, list[str]] = {}
    for _ in range(args.repeats):
        for rate in (float(r) for r in args.rates.split(",")):
            pair = measure_pair(rate, args.seconds, env)
            pair_share[rate] = max(pair_share.get(rate, 0.0), pair.cores / cores)
            for rig in RIGS:
                g = graph_row(rig, rate, args.seconds, args.domain_id)
                ratio = g["cpu_per_period_s"] / pair.cpu_per_period_s
                ratios.append(ratio)
                misses.setdefault(rate, []).append(f"{rig} {g['missed_pct']:.2f} %")
                print(
                    f"| {rate:g} | {rig} | **{ratio:.1f}** | {g['cpu_per_period_s'] * 1e6:.0f} | "
                    f"{pair.cpu_per_period_s * 1e6:.0f} | {g['cores']:.2f} | {pair.cores:.2f} | "
                    f"{g['missed']} of {g['intervals']} ({g['missed_pct']:.2f} %) | "
                    f"{g['lat_p50']:.2f} / {g['lat_p99']:.2f} / {g['lat_max']:.1f} | {load()} |",
                    flush=True,
                )
    print(f"\nratio median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f})")
    under = [rate for rate, share in pair_share.items() if share < 0.3]
    if under:
        rate = max(under)
        print(
            f"highest rate with the bare pair under 30 % of the cores: {rate:g} Hz "
            f"(pair {pair_share[rate] * 100:.0f} %); graph missed deadlines there: {', '.join(misses[rate])}"
        )
    else:
        print("the bare pair took 30 % of the cores or more at every rate measured")


if __name__ == "__main__":
    main()
