"""What the live view costs the lockstep loop: periods per wall second with and without `pam-live`.

    .venv/bin/python bench/live_cost.py [--periods 4000] [--repeats 3]

Single PAM, one process per node (as bench/dds_loop.py), three variants run in turn so that the
machine's other load falls on all of them alike: no live view; `pam-run --live` with no client;
`pam-run --live` with a client subscribed to every channel (raw topics, signals, diagnostics),
reading all it is sent. Periods per wall second between the plant's "graph ready" and "run
complete" log lines; the medians over the repeats. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dds_loop import _loop_wall

from pam_tools.live.client import FoxgloveClient

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 100.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def watch(port: int, stop: threading.Event, received: dict[str, int]) -> None:
    """Subscribe to every advertised channel and read until told to stop."""
    client = FoxgloveClient(port, timeout_s=60)
    client.advertised.wait(30)
    time.sleep(0.3)  # the whole advertisement
    client.subscribe(sorted({c["topic"] for c in client.channels.values()}))
    while not stop.is_set():
        time.sleep(0.05)
    received["messages"] = sum(len(v) for v in client.messages.values())
    client.close()


def one_run(periods: int, domain: int, variant: str) -> tuple[float, int]:
    """(periods per wall s of the loop, messages the client received)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        port = free_port()
        extra = ["--live", str(port)] if variant != "without" else []
        stop, received = threading.Event(), {"messages": 0}
        watcher = threading.Thread(target=watch, args=(port, stop, received), daemon=True)
        if variant == "client":
            watcher.start()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pam_tools.run.cli",
                str(ROOT / "config" / "single_pam.yaml"),
                "--duration",
                str(periods / RATE_HZ),
                "--out",
                str(out),
                "--domain-id",
                str(domain),
                "--quiet",
                *extra,
            ],
            check=True,
        )
        stop.set()
        if variant == "client":
            watcher.join(30)
        ticks = json.loads((out / "metrics.json").read_text())["run"]["message_counts"]["/pam/state"]
        return ticks / _loop_wall(out), received["messages"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--domain-id", type=int, default=78)
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"single PAM lockstep, {args.periods} periods, one process per node"
    )
    variants = {
        "without": "no live view",
        "live": "pam-run --live, no client",
        "client": "pam-run --live, a client on every channel",
    }
    rates: dict[str, list[float]] = {v: [] for v in variants}
    received: list[int] = []
    for _ in range(args.repeats):
        for variant in variants:
            rate, messages = one_run(args.periods, args.domain_id, variant)
            rates[variant].append(rate)
            if variant == "client":
                received.append(messages)
    print("| variant | periods per wall s (each run) | median |")
    print("|---|---|---|")
    for variant, label in variants.items():
        print(f"| {label} | {', '.join(f'{r:.0f}' for r in rates[variant])} | {np.median(rates[variant]):.0f} |")
    print(f"client received {', '.join(str(m) for m in received)} messages per run")


if __name__ == "__main__":
    main()
