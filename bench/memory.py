"""Memory: resident set size of every process of a realtime run, at the start and after N minutes.

    .venv/bin/python bench/memory.py [--minutes 10] [--layout loop|nodes] [--domain-id 79]

Runs `pam-run config/single_pam.yaml --mode realtime` (100 Hz; `--layout loop`, the default: the
one-process loop with its recorder, guard and parameter host, `--stall-limit 1`; `--layout nodes`:
one process per node) and samples /proc/<pid>/status VmRSS of pam-run and every process below it,
named by role (`bench/realtime_layouts.py`'s `run_processes`), every 10 s from 10 s after the run's
"graph ready" on. Prints start, end, max and the growth per process as a Markdown table. Figures,
not pass/fail.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from realtime_layouts import READY_LOG, run_processes, stop, wait_ready  # bench/: the script's directory, on sys.path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_S = 10.0
END_WAIT_S = 600.0  # for pam-run after the run's end, before it and its processes are stopped
SETTLE_S = 10.0  # after "graph ready": every process of the run is up and past its start-up (the parameter host)


def rss_kb(pid: int) -> int | None:
    """VmRSS of `pid` (kB), None once it has ended."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def sample(pids: dict[str, int], samples: dict[str, list[int]]) -> None:
    for role, pid in pids.items():
        value = rss_kb(pid)
        if value is not None:
            samples.setdefault(role, []).append(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--layout", choices=("loop", "nodes"), default="loop")
    parser.add_argument("--domain-id", type=int, default=79)
    args = parser.parse_args()
    seconds = args.minutes * 60.0
    samples: dict[str, list[int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, "-m", "pam_tools.run.cli", str(ROOT / "config" / "single_pam.yaml")]
        command += ["--mode", "realtime", "--layout", args.layout, "--duration", f"{seconds + SETTLE_S:g}"]
        command += ["--out", str(out := Path(tmp) / "run"), "--domain-id", str(args.domain_id), "--quiet"]
        command += ["--min-controlled", "0"]  # a figure, not a verdict
        if args.layout == "loop":  # a late tick is counted, not ended by the guard: a loaded machine stalls
            command += ["--stall-limit", "1"]
        runner = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not wait_ready(runner, out / "logs" / READY_LOG[args.layout]):
            runner.kill()
            sys.exit(f"memory: the run did not get ready (pam-run exit {runner.wait()})")
        time.sleep(SETTLE_S)
        pids = run_processes(runner.pid)
        sample(pids, samples)
        deadline = time.monotonic() + seconds - 3.0
        while time.monotonic() < deadline and runner.poll() is None:
            time.sleep(min(SAMPLE_S, max(deadline - time.monotonic(), 0.1)))
            sample(pids, samples)
        try:  # pam-run then writes metrics and a plot of every tick: minutes on a loaded 2-core machine
            runner.wait(END_WAIT_S)
        except subprocess.TimeoutExpired:
            stop(runner, 10.0)
    print(
        f"realtime single PAM at 100 Hz, `--layout {args.layout}`, for {args.minutes:g} min; RSS in MB, "
        f'sampled every {SAMPLE_S:g} s from {SETTLE_S:g} s after the run\'s "graph ready"; pam-run exit '
        f"{runner.returncode}\n"
    )
    print("| process | start | end | max | growth |\n|---|---|---|---|---|")
    for role, values in samples.items():
        print(
            f"| {role} | {values[0] / 1024:.1f} | {values[-1] / 1024:.1f} | {max(values) / 1024:.1f} | "
            f"{(values[-1] - values[0]) / 1024:+.1f} |"
        )


if __name__ == "__main__":
    main()
