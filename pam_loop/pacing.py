"""The loop thread's clock: absolute deadlines one period apart, and what a late tick counts as.

A deadline grid on CLOCK_MONOTONIC (never drifts with the work of a tick); a tick that wakes more
than a whole period late skips the deadlines it missed instead of running them back to back (a
burst of stale ticks helps no rig), as ros2_control's controller manager does on an overrun. A
missed deadline is a sample more than `MISSED_FACTOR` periods after the one before: the plant's
own count in every layout (`late_ticks` on /diagnostics), so layouts compare on one definition.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pam_interfaces.rig import MISSED_FACTOR

_PR_SET_TIMERSLACK = 29  # linux/prctl.h
LATENCY_SAMPLES_MAX = 100_000  # between two reports: bounded memory whatever the rate


class Pacer:
    """Sleeps the calling thread to the next deadline of a grid `period_ns` apart."""

    def __init__(
        self,
        period_ns: int,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        gate: LoopGate | None = None,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns}")
        self.period_ns = period_ns
        self.gate = gate  # told when the thread sleeps and wakes
        self.clock, self.sleep = clock, sleep
        self.next_ns: int | None = None
        self.skipped = 0  # deadlines passed over after an overrun

    def start(self) -> None:
        """The grid starts now: the first `wait` returns one period from now."""
        self.next_ns = self.clock() + self.period_ns

    def wait(self) -> None:
        """Until the next deadline (at once if it passed); then the one after it is due."""
        if self.next_ns is None:
            self.start()
        assert self.next_ns is not None
        now = self.clock()
        remaining = self.next_ns - now
        if remaining > 0:
            if self.gate is not None:
                self.gate.sleeping(self.next_ns)
            self.sleep(remaining / 1e9)
            if self.gate is not None:
                self.gate.awake()
            self.next_ns += self.period_ns
            return
        behind = -remaining // self.period_ns  # whole periods missed beyond this deadline
        self.skipped += behind
        self.next_ns += (behind + 1) * self.period_ns


class LoopGate:
    """Another thread of the loop process works while the loop thread sleeps, and never starts within
    `margin_ns` of its next wake-up: both share the GIL, and a thread holding it when the loop wakes keeps
    the loop waiting (CPython hands it over only at the switch interval, or when a C call returns).

    The loop thread calls `sleeping(wake_ns)` before it sleeps and `awake()` after; the other thread
    calls `wait_turn()` before each piece of work (a message to publish). A loop more than `max_wait_ns`
    busy (an overrun) does not hold the other thread back longer: its topics must not stall for good."""

    def __init__(
        self,
        margin_ns: int,
        max_wait_ns: int,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.margin_ns, self.max_wait_ns = margin_ns, max_wait_ns
        self.clock, self.sleep = clock, sleep
        self.wake_ns = 0  # when the loop thread wakes next
        self.busy = False
        self.waited = 0  # times the other thread held back

    def sleeping(self, wake_ns: int) -> None:
        self.wake_ns, self.busy = wake_ns, False

    def awake(self) -> None:
        self.busy = True

    def wait_turn(self) -> None:
        started = self.clock()
        while True:
            now = self.clock()
            if now - started > self.max_wait_ns:
                return
            if self.busy:
                pause = self.margin_ns
            else:
                left = self.wake_ns - now
                if left > self.margin_ns:
                    return
                pause = max(left, 0) + self.margin_ns  # past the wake-up and the loop's tick
            self.waited += 1
            self.sleep(pause / 1e9)


@dataclass
class TickTiming:
    """Missed deadlines and sample-to-command latency of the ticks run so far."""

    period_ns: int
    ticks: int = 0
    late_ticks: int = 0  # samples more than MISSED_FACTOR periods after the one before
    worst_gap_ns: int = 0
    latency_ns: list[int] = field(default_factory=list)  # since the last `latency_report`
    _last_stamp_ns: int | None = None

    def record(self, stamp_ns: int, latency_ns: int) -> None:
        if self._last_stamp_ns is not None:
            gap = stamp_ns - self._last_stamp_ns
            if gap > MISSED_FACTOR * self.period_ns:
                self.late_ticks += 1
            self.worst_gap_ns = max(self.worst_gap_ns, gap)
        self._last_stamp_ns = stamp_ns
        self.ticks += 1
        if len(self.latency_ns) < LATENCY_SAMPLES_MAX:
            self.latency_ns.append(latency_ns)

    def take_latency_ms(self) -> list[float]:
        """The sample-to-command latencies [ms] since the last call (then forgotten)."""
        samples, self.latency_ns = self.latency_ns, []
        return [ns / 1e6 for ns in samples]


def tighten_timer_slack() -> None:
    """1 ns timer slack for the calling thread (Linux: 50 us by default for ordinary threads)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)


_SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}
SHORT_SLICE_NS = 100_000  # the loop thread's requested time slice (EEVDF; the default is 0.75-3 ms)


class _SchedAttr(ctypes.Structure):
    _fields_ = [
        ("size", ctypes.c_uint32),
        ("sched_policy", ctypes.c_uint32),
        ("sched_flags", ctypes.c_uint64),
        ("sched_nice", ctypes.c_int32),
        ("sched_priority", ctypes.c_uint32),
        ("sched_runtime", ctypes.c_uint64),
        ("sched_deadline", ctypes.c_uint64),
        ("sched_period", ctypes.c_uint64),
        ("sched_util_min", ctypes.c_uint32),
        ("sched_util_max", ctypes.c_uint32),
    ]


def request_short_slice(slice_ns: int = SHORT_SLICE_NS) -> str:
    """Ask the kernel (EEVDF, Linux 6.12+) for a short time slice for the calling, ordinary thread: a
    thread with a shorter slice preempts a busy one as it wakes, instead of waiting out the busy one's
    slice (several ms: a late tick at 1 kHz). Needs no privilege. '' when set, else why not."""
    number = _SYS_SCHED_SETATTR.get(os.uname().machine)
    if number is None or not sys.platform.startswith("linux"):
        return "short time slice: not on this platform"
    attr = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.SCHED_OTHER, sched_runtime=slice_ns)
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(number, 0, ctypes.byref(attr), 0) != 0:
        return f"short time slice refused ({os.strerror(ctypes.get_errno())})"
    return ""


def pin_thread(cpu: int) -> str:
    """Run the calling thread on CPU `cpu` only (-1: anywhere); '' when done, else why not."""
    if cpu < 0:
        return ""
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError) as err:
        return f"CPU {cpu} refused ({err}): the loop runs on any CPU"
    return ""


def raise_thread_priority(priority: int) -> str:
    """SCHED_FIFO `priority` for the calling thread ('' when set, else why not)."""
    if priority <= 0:
        return ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        return f"SCHED_FIFO {priority} refused ({err.strerror}): the loop runs at normal priority"
    return ""
