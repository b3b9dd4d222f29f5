"""Runs the stand-in loop (`standin_loop.py`) as a child with its guard, injects a fault, reads the result.

Every process is bounded: the stand-in exits by itself after `max_s`, the guard after acting,
and `Run.stop()` (always called, also on failure) SIGKILLs both if they are still there.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pam_loop.lifeline import GUARD_DONE, GUARD_TRIPPED, Lifeline

STANDIN = Path(__file__).with_name("standin_loop.py")


@dataclass
class Run:
    loop: subprocess.Popen[str]
    lifeline_path: Path
    report_path: Path
    guard_pid: int
    guard_fd: int = -1
    fault_ns: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def lifeline(self) -> Lifeline:
        return Lifeline.attach(self.lifeline_path)

    def fault(self, sig: int) -> None:
        """`sig` to the loop, with the time it was sent (CLOCK_MONOTONIC)."""
        self.fault_ns = time.monotonic_ns()
        os.kill(self.loop.pid, sig)

    def wait_guard(self, timeout_s: float = 5.0) -> int:
        """The guard's final lifeline state (tripped or done) once it ended, within `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        lifeline = self.lifeline
        try:
            while time.monotonic() < deadline:
                state = lifeline.guard_state
                if state in (GUARD_TRIPPED, GUARD_DONE) and self.guard_gone(0.5):
                    return state
                time.sleep(0.01)
            raise AssertionError(f"guard {self.guard_pid} still running after {timeout_s} s (state {state})")
        finally:
            lifeline.close()

    def guard_gone(self, timeout_s: float) -> bool:
        return self.guard_fd < 0 or bool(select.select([self.guard_fd], [], [], timeout_s)[0])

    def report(self) -> dict:
        return json.loads(self.report_path.read_text())

    def stop(self) -> None:
        if self.loop.poll() is None:
            self.loop.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.loop.wait(timeout=5.0)
        if self.guard_fd >= 0:
            if not self.guard_gone(0.0):
                with contextlib.suppress(ProcessLookupError):
                    signal.pidfd_send_signal(self.guard_fd, signal.SIGKILL)
            os.close(self.guard_fd)
            self.guard_fd = -1


def start(tmp: Path, *args: str, ready_s: float = 15.0) -> Run:
    """The stand-in with `args`, once its guard watches (its `ready` line)."""
    lifeline = Path("/dev/shm") / f"pam_test_{os.getpid()}_{tmp.name}.lifeline"
    report = tmp / "guard_report.json"
    command = [sys.executable, str(STANDIN), "--lifeline", str(lifeline), "--report", str(report), *args]
    loop = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, start_new_session=True)
    run = Run(loop, lifeline, report, 0)
    assert loop.stdout is not None
    try:
        ready, _, _ = select.select([loop.stdout], [], [], ready_s)
        line = loop.stdout.readline().split() if ready else []
        assert line[:1] == ["ready"], f"stand-in did not start: {line} (exit {loop.poll()})"
        run.guard_pid = int(line[1])
        if run.guard_pid:
            run.guard_fd = os.pidfd_open(run.guard_pid)
    except BaseException:
        run.stop()
        raise
    return run


def device_path(tmp: Path) -> Path:
    return Path("/dev/shm") / f"pam_test_{os.getpid()}_{tmp.name}.fakedaq"


def start_warm(tmp: Path, *args: str, warm_s: float = 0.2, attempts: int = 3) -> Run:
    """`start`, then `warm_s` of ticking without a trip: on this shared 2-core VM even a SCHED_FIFO 50
    loop is, about once in 10^4 ticks at 1 kHz, late by more than the 2.5-period threshold, and the
    guard then rightly acts before the test's fault; such a run is started again (at most `attempts`)."""
    for _ in range(attempts):
        run = start(tmp, *args)
        time.sleep(warm_s)
        lifeline = run.lifeline
        tripped = lifeline.trip_report
        lifeline.close()
        if tripped is None:
            return run
        run.stop()
        print(f"stand-in late before the fault (guard: {tripped}); started again", file=sys.stderr)
    raise AssertionError(f"{attempts} stand-in runs in a row were late by more than the threshold before the fault")
