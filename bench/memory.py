"""Memory: resident set size of every node of a realtime run, at the start and after N minutes.

    .venv/bin/python bench/memory.py [--minutes 10]

Runs the single PAM graph in realtime mode (plant, regulator, reference, controller,
recorder as separate processes) and samples /proc/<pid>/status VmRSS of each every 10 s.
Prints start, end and the growth per node. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = ("recorder_node", "regulator_node", "reference_node", "controller_node", "plant_node")


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def node_pids(out: Path) -> dict[str, int]:
    pids = {}
    for name in NODES:
        found = subprocess.run(
            ["pgrep", "-f", f"{name}.*{out}"], capture_output=True, text=True, check=False
        ).stdout.split()
        if found:
            pids[name] = int(found[0])
    return pids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--domain-id", type=int, default=79)
    args = parser.parse_args()
    seconds = args.minutes * 60.0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        runner = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "pam_tools.run.cli",
                str(ROOT / "config" / "single_pam.yaml"),
                "--mode",
                "realtime",
                "--duration",
                str(seconds + 5.0),
                "--out",
                str(out),
                "--domain-id",
                str(args.domain_id),
                "--quiet",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(8.0)
        pids = node_pids(out)
        start = {name: rss_kb(pid) for name, pid in pids.items()}
        samples = {name: [value] for name, value in start.items()}
        deadline = time.monotonic() + seconds - 3.0
        while time.monotonic() < deadline and runner.poll() is None:
            time.sleep(min(10.0, max(deadline - time.monotonic(), 0.1)))
            for name, pid in pids.items():
                samples[name].append(rss_kb(pid))
        runner.wait(120)
    print(f"realtime single PAM at 100 Hz for {args.minutes:g} min; RSS in MB")
    print("| node | start | end | max | growth |\n|---|---|---|---|---|")
    for name, values in samples.items():
        print(
            f"| {name} | {values[0] / 1024:.1f} | {values[-1] / 1024:.1f} | {max(values) / 1024:.1f} | "
            f"{(values[-1] - values[0]) / 1024:+.1f} |"
        )


if __name__ == "__main__":
    main()
