"""The guard's own CPU while it watches a loop beating at 1 kHz (and 500 Hz), by its poll period.

The stand-in loop (test/pam_loop/standin_loop.py) beats for `--seconds`; the guard's utime + stime
are read from /proc/<pid>/stat at the start and the end of that window (clock ticks of 10 ms, so
a window of 10 s resolves 0.1 %). poll_s is given in periods: 0.25, 1, and 1000 (then the guard
only wakes at the heartbeat's deadline, 2.5 periods after the last beat it saw: about every 2
periods). A run in which the loop was late by the threshold (the guard acted) gives no figure.

    .venv/bin/python bench/guard_cpu.py --seconds 10
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test.pam_loop.harness import start

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S  # utime, stime


def sched(pid: int) -> str:
    policy = os.sched_getscheduler(pid)
    return f"fifo{os.sched_getparam(pid).sched_priority}" if policy == os.SCHED_FIFO else "other"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--attempts", type=int, default=4)
    args = parser.parse_args()
    for rate in (1000.0, 500.0):
        for poll in (0.25, 1.0, 1000.0):
            for _ in range(args.attempts):
                figure = measure(rate, poll, args.seconds)
                if figure:
                    break
            print(f"{rate:.0f} Hz, poll_s = {poll:g} periods: {figure or 'the loop was late every time, no figure'}")


def measure(rate: float, poll: float, seconds: float) -> str:
    """The guard's CPU share over `seconds`, or '' when the loop was late by the threshold (the guard acted)."""
    with tempfile.TemporaryDirectory() as tmp:
        run = start(Path(tmp), "--rate", str(rate), "--poll", str(poll), "--max-s", str(seconds + 5))
        try:
            time.sleep(0.5)
            before, t0 = cpu_s(run.guard_pid), time.monotonic()
            policy = sched(run.guard_pid)
            time.sleep(seconds)
            tripped = run.lifeline.trip_report
            if tripped is not None:
                print(f"  (the loop was {(tripped.detected_ns - tripped.last_beat_ns) * 1e-6:.2f} ms late: again)")
                return ""
            used, wall = cpu_s(run.guard_pid) - before, time.monotonic() - t0
        finally:
            run.stop()
            run.lifeline_path.unlink(missing_ok=True)
    return f"guard CPU {100 * used / wall:.2f} % of one core ({used:.2f} s in {wall:.1f} s, {policy})"


if __name__ == "__main__":
    main()
