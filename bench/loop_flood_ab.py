"""Do a stray's service floods move the loop's deadlines? The same loop run, quiet and flooded, interleaved.

    .venv/bin/python bench/loop_flood_ab.py [--runs 3] [--seconds 8] [--rate 1000] [--rt-priority N]

Each round runs `pam-run config/single_pam.yaml --mode realtime` (the one-process loop, single PAM at
`--rate` Hz, `--stall-limit 1` so that a late tick is counted rather than ended by the guard) three
ways: quiet; with `bench/param_flood.py` sending get_parameters of 200,000 names to plant, regulator
and pid once a second (the parameter host answers them, `pam_loop.param_host`); with calls of
`/pam/pid/get_state` (lifecycle_msgs/GetState, served by the loop process itself) at up to 1,000 a
second. Printed: the missed deadlines of each run (metrics.json `timing`, the plant's own count) and
the medians per way, with the machine and the load average. Figures, not pass/fail; bounded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WAYS = ("quiet", "param_flood", "get_state_flood")


def get_state_flood(domain: int, rate_hz: float, seconds: float, stop: threading.Event) -> tuple[int, int]:
    """(sent, answered) calls of /pam/pid/get_state at `rate_hz` for `seconds`, at most 20 outstanding."""
    import rclpy
    from lifecycle_msgs.srv import GetState

    os.environ["ROS_DOMAIN_ID"] = str(domain)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("get_state_flood", context=context)
    client = node.create_client(GetState, "/pam/pid/get_state")
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    sent = answered = 0
    pending: list = []
    try:
        deadline = time.monotonic() + 30.0
        while not client.service_is_ready() and time.monotonic() < deadline and not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + seconds
        next_call = time.monotonic()
        while time.monotonic() < end and not stop.is_set():
            if time.monotonic() >= next_call and len(pending) < 20:
                pending.append(client.call_async(GetState.Request()))
                sent += 1
                next_call += 1.0 / rate_hz
            executor.spin_once(timeout_sec=0.0005)
            done = [f for f in pending if f.done()]
            answered += len(done)
            pending = [f for f in pending if not f.done()]
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    return sent, answered


def one_run(way: str, args: argparse.Namespace, round_index: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"loop_flood_{way}_"))
    domain = args.domain_id + round_index % 5
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    command = [
        sys.executable, "-m", "pam_tools.run.cli", "config/single_pam.yaml", "--mode", "realtime",
        "--duration", f"{args.seconds:g}", "--set", f"rig.timing.control_rate_hz={args.rate:g}",
        "--out", str(out / "run"), "--domain-id", str(domain), "--quiet", "--stall-limit", "1",
        *(("--rt-priority", str(args.rt_priority)) if args.rt_priority else ()),
    ]  # fmt: skip
    run = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    flood_note = ""
    stop = threading.Event()
    try:
        log = out / "run" / "logs" / "rig_loop.log"
        started = time.monotonic()
        while (
            run.poll() is None
            and time.monotonic() - started < 60
            and not (log.exists() and "graph ready" in log.read_text())
        ):
            time.sleep(0.05)
        flood_s = max(args.seconds - 2.0, 1.0)
        if way == "param_flood":
            flood = subprocess.run(
                [
                    sys.executable,
                    "bench/param_flood.py",
                    "--domain",
                    str(domain),
                    "--names",
                    "200000",
                    "--rate-hz",
                    "1",
                    "--seconds",
                    f"{flood_s:g}",
                    "--timeout",
                    "10",
                ],
                cwd=ROOT,
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
            )
            flood_note = " | ".join(line.strip() for line in flood.stdout.splitlines() if "/pam/" in line)[:300]
        elif way == "get_state_flood":
            sent, answered = get_state_flood(domain, 1000.0, flood_s, stop)
            flood_note = f"get_state sent {sent}, answered {answered} in {flood_s:g} s"
        _, stderr = run.communicate(timeout=args.seconds + 120)
    finally:
        stop.set()
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            try:
                run.wait(15)
            except subprocess.TimeoutExpired:
                run.kill()
    metrics = out / "run" / "metrics.json"
    timing = json.loads(metrics.read_text()).get("timing", {}) if metrics.exists() else {}
    return {
        "way": way,
        "exit": run.returncode,
        "missed_pct": timing.get("missed_pct"),
        "missed": timing.get("missed"),
        "latency_p99_ms": timing.get("latency_ms_p99"),
        "flood": flood_note,
        "error": "" if metrics.exists() else stderr.strip().splitlines()[-1:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--domain-id", type=int, default=220)
    parser.add_argument("--rt-priority", type=int, default=0, help="the loop thread at SCHED_FIFO N (0: none)")
    args = parser.parse_args()
    now = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; {now}")
    print(f"command: {' '.join(sys.argv)}; load average before {os.getloadavg()}")
    results: dict[str, list[dict]] = {way: [] for way in WAYS}
    for round_index in range(args.runs):
        for way in WAYS:
            row = one_run(way, args, round_index)
            results[way].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)  # progress; the table is stdout
    print(f"load average after {os.getloadavg()}")
    print("| way | missed % per run | median | p99 latency ms (median) |")
    print("|---|---|---|---|")
    for way, rows in results.items():
        missed = [r["missed_pct"] for r in rows if r["missed_pct"] is not None]
        p99 = [r["latency_p99_ms"] for r in rows if r["latency_p99_ms"] is not None]
        print(
            f"| {way} | {', '.join(f'{m:.2f}' for m in missed) or '-'} | "
            f"{statistics.median(missed):.2f} | {statistics.median(p99):.3f} |"
            if missed and p99
            else f"| {way} | - | - | - |"
        )


if __name__ == "__main__":
    main()
