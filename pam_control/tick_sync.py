"""Which messages a controller law runs on: the tick synchroniser (pure, no rclpy).

A controller gets four streams: state, pressure (pressure/measured) and reference of each
plant tick, and pressure/applied, the setpoint the regulator let through. `add(kind,
stamp_ns, msg)` feeds one message and returns the inputs of one tick when they are complete,
else None (like ros2/message_filters' policies, without their callback registry):

- `LockstepSync` (timing mode lockstep), an exact-time policy: tick t is released once the
  state, pressure and reference stamped t and the applied stamped t - period have arrived (at
  t == 0, the first tick, no applied is waited for; the one stamped -period is passed if
  present, else None). Arrival order does not matter. Each tick is released at most once,
  in increasing stamp order; messages of a released (or skipped) tick are dropped and
  counted. The regulator publishes one applied per tick in lockstep (a tick the controller
  missed is closed as `held` on the next state), so every tick is released in a healthy run.
- `LatestSync` (realtime): keeps the latest of each stream and releases on every state,
  once a pressure and a reference have been seen; applied is the latest one (None before).

Memory of `LockstepSync` is bounded: after releasing tick t it keeps nothing older than
what tick t + period needs (state/pressure/reference after t, applied from t on), and each
stream holds at most `capacity` stamps. When a stream is full, the stamp farthest in the
future is dropped (the earliest ticks are the ones the lockstep needs next, so a flood of
future stamps cannot push them out). The default capacity is the depth of the data topics'
reader queue (STREAM_QOS, 1000): a lag the DDS reader survives, the synchroniser does too.

Why a release mark, not only buffers keyed by stamp: a late trio of an older tick is never released
after a newer one (the law's time would run backwards), and a full duplicate of a tick does not run
the law twice; both are dropped as stale. For every arrival order in which ticks are released once
and in order, the released inputs are those of plain dict matching, message for message
(test/pam_control/test_tick_sync.py checks against it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NoReturn

STATE = "state"
PRESSURE = "pressure"
REFERENCE = "reference"
APPLIED = "applied"
KINDS = (STATE, PRESSURE, REFERENCE, APPLIED)

DEFAULT_CAPACITY = 1000  # stamps per stream; = the reader queue depth of the data topics (STREAM_QOS)


@dataclass(frozen=True)
class TickInputs:
    """What the law runs on for one tick: the tick's state, pressure, reference, and the
    applied pressure of the tick before (None at the first tick, or in realtime before any)."""

    state: Any
    pressure: Any
    reference: Any
    applied: Any | None


@dataclass
class DropCounts:
    """Messages the synchroniser discarded, by reason (exposed on /diagnostics)."""

    stale: int = 0  # arrived for a tick at or before the last released one
    overflow: int = 0  # a stream was full (`capacity`): its farthest-future stamp went
    expired: int = 0  # buffered for a tick that was passed over by a release, never used

    @property
    def total(self) -> int:
        return self.stale + self.overflow + self.expired


def _unknown_kind(kind: str) -> NoReturn:
    raise ValueError(f"tick sync: unknown stream kind {kind!r} (expected one of {', '.join(KINDS)})")


@dataclass
class LockstepSync:
    """Exact-time matching of the four streams per tick (see the module docstring)."""

    period_ns: int
    capacity: int = DEFAULT_CAPACITY
    released_ns: int | None = field(default=None, init=False)  # stamp of the last released tick
    dropped: DropCounts = field(default_factory=DropCounts, init=False)
    _buffers: dict[str, dict[int, Any]] = field(
        default_factory=lambda: {kind: {} for kind in KINDS}, init=False, repr=False
    )

    def __post_init__(self) -> None:
        if self.period_ns <= 0:
            raise ValueError(f"tick sync: period_ns must be > 0, got {self.period_ns}")
        if self.capacity < 1:
            raise ValueError(f"tick sync: capacity must be >= 1, got {self.capacity}")

    def add(self, kind: str, stamp_ns: int, msg: Any) -> TickInputs | None:
        """Feed one message; the inputs of the tick it completes, or None.

        A state, pressure or reference completes its own tick; an applied completes the next
        one (stamp + period). A second message of the same stream and stamp replaces the first.
        """
        buffer = self._buffers.get(kind)
        if buffer is None:
            _unknown_kind(kind)
        tick_ns = stamp_ns + self.period_ns if kind == APPLIED else stamp_ns
        if self.released_ns is not None and tick_ns <= self.released_ns:
            self.dropped.stale += 1
            return None
        buffer[stamp_ns] = msg
        if len(buffer) > self.capacity:
            del buffer[max(buffer)]
            self.dropped.overflow += 1
        return self._release(tick_ns)

    def _release(self, tick_ns: int) -> TickInputs | None:
        buffers = self._buffers
        states, pressures, references, applied = buffers[STATE], buffers[PRESSURE], buffers[REFERENCE], buffers[APPLIED]
        previous_ns = tick_ns - self.period_ns
        if not (tick_ns in states and tick_ns in pressures and tick_ns in references):
            return None
        if tick_ns != 0 and previous_ns not in applied:
            return None
        inputs = TickInputs(
            states.pop(tick_ns), pressures.pop(tick_ns), references.pop(tick_ns), applied.pop(previous_ns, None)
        )
        self.released_ns = tick_ns
        for kind, buffer in buffers.items():  # what tick + period needs: streams after tick, applied from tick on
            if not buffer:
                continue
            keep_from_ns = tick_ns if kind == APPLIED else tick_ns + 1
            for stale in [stamp for stamp in buffer if stamp < keep_from_ns]:
                del buffer[stale]
                self.dropped.expired += 1
        return inputs

    def buffered(self) -> dict[str, int]:
        """How many stamps each stream holds now."""
        return {kind: len(buffer) for kind, buffer in self._buffers.items()}


@dataclass
class LatestSync:
    """Realtime: the latest of each stream, released on every state (see the module docstring)."""

    _latest: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def add(self, kind: str, stamp_ns: int, msg: Any) -> TickInputs | None:
        """Feed one message; on a state, the inputs to run on now (None until pressure and reference came)."""
        if kind not in KINDS:
            _unknown_kind(kind)
        if kind != STATE:
            self._latest[kind] = msg
            return None
        pressure, reference = self._latest.get(PRESSURE), self._latest.get(REFERENCE)
        if pressure is None or reference is None:
            return None
        return TickInputs(msg, pressure, reference, self._latest.get(APPLIED))


def tick_sync(lockstep: bool, period_ns: int, capacity: int = DEFAULT_CAPACITY) -> LockstepSync | LatestSync:
    """The policy of a timing mode: exact-time per tick in lockstep, latest-of-each in realtime."""
    return LockstepSync(period_ns, capacity) if lockstep else LatestSync()
