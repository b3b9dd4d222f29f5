"""The loop's heartbeat and output registers in shared memory, read by the guard process.

One file (under /dev/shm for a rig run), mapped by the loop and by the guard, fixed layout,
little-endian, every field 8-byte aligned (so a reader never sees half of a field):

    offset  type        field                 written by
    0       8s          magic b"PAMLIFE\\0"    loop (create)
    8       u32         version (1)           loop (create)
    12      u32         n outputs             loop (create)
    16      i64         trip_after_ns         loop (create)
    24      i64         loop pid              loop (create)
    32      u32         finished (0/1)        loop (finish)
    36      u32         guard state           guard: 0 not yet, 1 watching, 2 tripped, 3 done (finished)
    40      i64         guard pid             guard
    48      u32         trip reason           guard: 0 none, 1 loop died, 2 pipe EOF, 3 stall
    52      u32         reserved
    56      i64         trip detected ns      guard
    64      i64         safe written ns       guard
    72      u64         counter at trip       guard
    80      i64         last beat ns at trip  guard
    88      ...         reserved up to 128
    128     u64         counter               loop (beat)
    136     i64         last beat ns          loop (beat; CLOCK_MONOTONIC)
    144     f64[n]      outputs               loop (beat); the guard writes the safe values here (sim)
    144+8n  f64[n]      safe values           loop (create)

`beat()` stores the outputs, then the counter, then the time, each value by one aligned 8-byte
store through a ctypes view (`struct.pack_into` zero-fills its target before packing, so a
concurrent reader could see a beat time of 0); the cost is measured by `bench/lifeline_cost.py`.
While the loop runs, a reader may see the outputs of two consecutive beats mixed (each value
whole); once it is dead or stopped they are exact.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

MAGIC = b"PAMLIFE\0"
VERSION = 1
_HEADER = struct.Struct("<8sIIqq")  # magic, version, n, trip_after_ns, loop pid
_FINISHED = struct.Struct("<I")
_FINISHED_AT = 32
_GUARD_STATE_AT = 36
_GUARD_PID = struct.Struct("<q")
_GUARD_PID_AT = 40
_TRIP = struct.Struct("<IIqqQq")  # reason, reserved, detected ns, safe ns, counter, last beat ns
_TRIP_AT = 48
_BEAT_AT = 128
_OUTPUTS_AT = 144

GUARD_NOT_YET, GUARD_WATCHING, GUARD_TRIPPED, GUARD_DONE = 0, 1, 2, 3
TRIP_NONE, TRIP_DIED, TRIP_PIPE_EOF, TRIP_STALL = 0, 1, 2, 3
TRIP_REASONS = {TRIP_NONE: "", TRIP_DIED: "loop died", TRIP_PIPE_EOF: "pipe EOF", TRIP_STALL: "stall"}


class LifelineError(RuntimeError):
    """A lifeline file that is missing, too short, or of another layout."""


@dataclass(frozen=True)
class TripReport:
    """What the guard recorded in the lifeline when it acted."""

    reason: str
    detected_ns: int
    safe_ns: int
    counter: int
    last_beat_ns: int

    @property
    def time_to_safe_s(self) -> float:
        """From the loop's last beat to the guard's safe write."""
        return (self.safe_ns - self.last_beat_ns) * 1e-9


class Lifeline:
    """A mapped lifeline file: `create` on the loop side, `attach` on the guard side."""

    def __init__(self, path: Path, buffer: mmap.mmap, outputs: int) -> None:
        self.path = path
        self._mm = buffer
        self.n = outputs
        self._vector = struct.Struct(f"<{outputs}d")
        self._count_reg = ctypes.c_uint64.from_buffer(buffer, _BEAT_AT)
        self._time_reg = ctypes.c_int64.from_buffer(buffer, _BEAT_AT + 8)
        self._out_reg = (ctypes.c_double * outputs).from_buffer(buffer, _OUTPUTS_AT)
        self._finished_reg = ctypes.c_uint32.from_buffer(buffer, _FINISHED_AT)
        self._counter = self.counter

    @staticmethod
    def size(outputs: int) -> int:
        return _OUTPUTS_AT + 16 * outputs

    @classmethod
    def create(cls, path: Path, outputs: int, safe: Sequence[float], trip_after_s: float) -> Lifeline:
        """A fresh lifeline (an old file at `path` is replaced); the outputs start at the safe values."""
        if outputs < 1 or len(safe) != outputs:
            raise LifelineError(f"{path}: {outputs} outputs but {len(safe)} safe values")
        if not trip_after_s > 0.0:
            raise LifelineError(f"{path}: trip_after_s must be > 0, got {trip_after_s}")
        path = Path(path)
        size = cls.size(outputs)
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        with open(tmp, "w+b") as f:
            f.truncate(size)
            buffer = mmap.mmap(f.fileno(), size)
        os.replace(tmp, path)  # a reader never maps a half-written header
        _HEADER.pack_into(buffer, 0, MAGIC, VERSION, outputs, round(trip_after_s * 1e9), os.getpid())
        lifeline = cls(path, buffer, outputs)
        lifeline._vector.pack_into(buffer, _OUTPUTS_AT + 8 * outputs, *safe)
        lifeline._out_reg[:] = list(safe)
        lifeline._time_reg.value = time.monotonic_ns()
        return lifeline

    @classmethod
    def attach(cls, path: Path) -> Lifeline:
        path = Path(path)
        try:
            with open(path, "r+b") as f:
                size = os.fstat(f.fileno()).st_size
                if size < _OUTPUTS_AT:
                    raise LifelineError(f"{path}: {size} bytes, shorter than the lifeline header")
                buffer = mmap.mmap(f.fileno(), size)
        except FileNotFoundError:
            raise LifelineError(f"{path}: no such lifeline") from None
        magic, version, outputs, _, _ = _HEADER.unpack_from(buffer, 0)
        if magic != MAGIC or version != VERSION:
            raise LifelineError(f"{path}: not a version-{VERSION} lifeline (magic {magic!r}, version {version})")
        if size < cls.size(outputs):
            raise LifelineError(f"{path}: {size} bytes, {cls.size(outputs)} needed for {outputs} outputs")
        return cls(path, buffer, outputs)

    # loop side
    def beat(self, outputs: Sequence[float]) -> None:
        """Once per tick, right after the outputs were written: store them, bump counter and time."""
        self._out_reg[:] = outputs  # type: ignore[call-overload]  # any sequence works; the stub says list
        self._counter += 1
        self._count_reg.value = self._counter
        self._time_reg.value = time.monotonic_ns()

    def finish(self) -> None:
        """Clean end: the loop made the outputs safe itself; the guard exits 0 without writing."""
        self._finished_reg.value = 1

    # readers
    @property
    def counter(self) -> int:
        return int(self._count_reg.value)

    @property
    def last_beat_ns(self) -> int:
        return int(self._time_reg.value)

    @property
    def outputs(self) -> tuple[float, ...]:
        return tuple(self._out_reg)

    @property
    def safe(self) -> tuple[float, ...]:
        return self._vector.unpack_from(self._mm, _OUTPUTS_AT + 8 * self.n)

    @property
    def trip_after_s(self) -> float:
        return _HEADER.unpack_from(self._mm, 0)[3] * 1e-9

    @property
    def loop_pid(self) -> int:
        return int(_HEADER.unpack_from(self._mm, 0)[4])

    @property
    def finished(self) -> bool:
        return bool(self._finished_reg.value)

    @property
    def guard_state(self) -> int:
        return int(_FINISHED.unpack_from(self._mm, _GUARD_STATE_AT)[0])

    @property
    def guard_pid(self) -> int:
        return int(_GUARD_PID.unpack_from(self._mm, _GUARD_PID_AT)[0])

    @property
    def state(self) -> str:
        """running / finished / tripped (<why>)."""
        report = self.trip_report
        if report is not None:
            return f"tripped ({report.reason})"
        return "finished" if self.finished else "running"

    @property
    def trip_report(self) -> TripReport | None:
        reason, _, detected, safe_ns, counter, last_beat = _TRIP.unpack_from(self._mm, _TRIP_AT)
        if reason == TRIP_NONE:
            return None
        return TripReport(TRIP_REASONS.get(reason, f"reason {reason}"), detected, safe_ns, counter, last_beat)

    # guard side
    def set_guard(self, state: int, pid: int | None = None) -> None:
        if pid is not None:
            _GUARD_PID.pack_into(self._mm, _GUARD_PID_AT, pid)
        _FINISHED.pack_into(self._mm, _GUARD_STATE_AT, state)

    def write_outputs(self, values: Sequence[float]) -> None:
        """The guard's safe write into the output registers (the `sim` output path)."""
        self._out_reg[:] = list(values)

    def record_trip(self, reason: int, detected_ns: int, safe_ns: int, counter: int, last_beat_ns: int) -> None:
        _TRIP.pack_into(self._mm, _TRIP_AT, reason, 0, detected_ns, safe_ns, counter, last_beat_ns)
        self.set_guard(GUARD_TRIPPED)

    def close(self, unlink: bool = False) -> None:
        del self._count_reg, self._time_reg, self._out_reg, self._finished_reg  # views must go before the map closes
        self._mm.close()
        if unlink:
            self.path.unlink(missing_ok=True)
