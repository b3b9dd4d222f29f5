"""A fake DAQ device whose analog-output registers and watchdog timer live in shared memory.

A real device's state lives outside the process that drives it: after that process is killed
the outputs keep their last value, or go to the watchdog's expiration states once its timer
expires. This model keeps the same state in a file (under /dev/shm for a rig run), so a test,
the guard, or a later process can read what the outputs are after the writer died.

`FakeWatchdogTask` has the calls of `nidaqmx.system.watchdog.WatchdogTask` (nidaqmx 1.7):
`WatchdogTask(device_name, task_name="", timeout=10)`, `cfg_watchdog_ao_expir_states(
[AOExpirationState(physical_channel, expiration_state, output_type)])`, `start()`,
`reset_timer()`, `expired`, `clear_expiration()`, `stop()`, `close()`. It is evaluated on
CLOCK_MONOTONIC, which every process shares: the timer has expired once now - last reset >
timeout, whoever looks; from then on (latched, as on the hardware) every channel with an
expiration state reads that state, writes fail (the cDAQ-9185/9189 manual: after expiry the
chassis performs no operation until reset) until `clear_expiration()`.

Layout (little-endian, every field aligned; the fields that change while others read are
written by single aligned stores through ctypes views, never by `struct.pack_into`, which
zero-fills before packing and could show a reader a reset time of 0):

    0     8s      magic b"PAMFDAQ\\0"
    8     u32     version (1)
    12    u32     n analog outputs
    16    u32     watchdog armed (0/1)
    20    u32     watchdog expired, latched (0/1)
    24    i64     watchdog timeout ns (-1 = never)
    32    i64     watchdog last reset ns (CLOCK_MONOTONIC)
    40    ...     reserved up to 64
    64    32s[n]  physical channel names ("Dev1/ao0"), NUL padded
    ..    f64[n]  written volts
    ..    f64[n]  expiration states (V)
    ..    u32[n]  expiration output type (0 = none configured, else the WatchdogAOExpirState value)
"""

from __future__ import annotations

import ctypes
import mmap
import os
import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

MAGIC = b"PAMFDAQ\0"
VERSION = 1
_HEAD = struct.Struct("<8sII")
_ARMED_AT, _EXPIRED_AT, _TIMEOUT_AT, _RESET_AT = 16, 20, 24, 32
_NAMES_AT = 64
_NAME = 32

# nidaqmx.constants.WatchdogAOExpirState values (checked against nidaqmx 1.7.0)
AO_VOLTAGE, AO_CURRENT, AO_NO_CHANGE = 10322, 10134, 10160


class FakeDeviceError(RuntimeError):
    """A missing or foreign device file, an unknown channel, or an operation on an expired device."""


class FakeDaqDevice:
    """The shared-memory device: AO registers and a watchdog timer model."""

    def __init__(self, path: Path, buffer: mmap.mmap, channels: list[str]) -> None:
        self.path = path
        self._mm = buffer
        self.channels = channels
        n = len(channels)
        written_at = _NAMES_AT + _NAME * n
        self._armed = ctypes.c_uint32.from_buffer(buffer, _ARMED_AT)
        self._expired = ctypes.c_uint32.from_buffer(buffer, _EXPIRED_AT)
        self._timeout = ctypes.c_int64.from_buffer(buffer, _TIMEOUT_AT)
        self._reset = ctypes.c_int64.from_buffer(buffer, _RESET_AT)
        self._written = (ctypes.c_double * n).from_buffer(buffer, written_at)
        self._states = (ctypes.c_double * n).from_buffer(buffer, written_at + 8 * n)
        self._types = (ctypes.c_uint32 * n).from_buffer(buffer, written_at + 16 * n)

    @staticmethod
    def size(n: int) -> int:
        return _NAMES_AT + _NAME * n + 20 * n

    @classmethod
    def create(cls, path: Path, channels: Sequence[str]) -> FakeDaqDevice:
        """A device at power-up (outputs 0 V, watchdog off); an old file at `path` is replaced."""
        path = Path(path)
        names = [str(c) for c in channels]
        if not names or any(len(c.encode()) >= _NAME for c in names):
            raise FakeDeviceError(f"{path}: need 1+ channel names shorter than {_NAME} bytes, got {names}")
        size = cls.size(len(names))
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        with open(tmp, "w+b") as f:
            f.truncate(size)
            buffer = mmap.mmap(f.fileno(), size)
        for i, name in enumerate(names):
            struct.pack_into(f"<{_NAME}s", buffer, _NAMES_AT + _NAME * i, name.encode())
        struct.pack_into("<q", buffer, _TIMEOUT_AT, -1)
        _HEAD.pack_into(buffer, 0, MAGIC, VERSION, len(names))
        os.replace(tmp, path)
        return cls(path, buffer, names)

    @classmethod
    def attach(cls, path: Path) -> FakeDaqDevice:
        path = Path(path)
        try:
            with open(path, "r+b") as f:
                size = os.fstat(f.fileno()).st_size
                buffer = mmap.mmap(f.fileno(), size) if size >= _NAMES_AT else None
        except FileNotFoundError:
            raise FakeDeviceError(f"{path}: no such fake device") from None
        if buffer is None:
            raise FakeDeviceError(f"{path}: {size} bytes, shorter than the device header")
        magic, version, n = _HEAD.unpack_from(buffer, 0)
        if magic != MAGIC or version != VERSION or size < cls.size(n):
            raise FakeDeviceError(f"{path}: not a version-{VERSION} fake device (magic {magic!r}, version {version})")
        names = [
            struct.unpack_from(f"<{_NAME}s", buffer, _NAMES_AT + _NAME * i)[0].rstrip(b"\0").decode() for i in range(n)
        ]
        return cls(path, buffer, names)

    def index(self, physical_channel: str) -> int:
        try:
            return self.channels.index(physical_channel)
        except ValueError:
            raise FakeDeviceError(f"{self.path}: no channel {physical_channel!r} (has {self.channels})") from None

    # the watchdog timer
    def watchdog(self) -> tuple[bool, bool, int, int]:
        """(armed, expired latch, timeout ns, last reset ns)."""
        return bool(self._armed.value), bool(self._expired.value), int(self._timeout.value), int(self._reset.value)

    def expiry_ns(self) -> int | None:
        """When the armed timer expires (or expired): last reset + timeout; None when not armed."""
        armed, _, timeout, last = self.watchdog()
        return last + timeout if armed and timeout >= 0 else None

    def expired(self, now_ns: int | None = None) -> bool:
        armed, latched, timeout, last = self.watchdog()
        if latched:
            return True
        now = time.monotonic_ns() if now_ns is None else now_ns
        return armed and timeout >= 0 and now - last > timeout

    def arm(self, timeout_ns: int) -> None:
        self._armed.value = 0
        self._timeout.value = timeout_ns
        self._reset.value = time.monotonic_ns()
        self._expired.value = 0
        self._armed.value = 1

    def disarm(self) -> None:
        self._armed.value = 0
        self._expired.value = 0

    def reset_timer(self) -> None:
        """Restart the timer; once it has expired it stays expired (latched) until cleared."""
        now = time.monotonic_ns()
        if self.expired(now):
            self._expired.value = 1
            return
        self._reset.value = now

    def clear_expiration(self) -> None:
        self._reset.value = time.monotonic_ns()
        self._expired.value = 0

    def set_expiration(self, index: int, state_v: float, output_type: int) -> None:
        self._states[index] = state_v
        self._types[index] = output_type

    # the analog outputs
    def write_ao(self, volts: Sequence[float]) -> None:
        """Write every channel's volts (in channel order); fails on an expired device."""
        if self.expired():
            self._expired.value = 1
            raise FakeDeviceError(f"{self.path}: watchdog expired, the device refuses writes until cleared")
        self._written[:] = list(volts)

    @property
    def written(self) -> tuple[float, ...]:
        return tuple(self._written)

    def outputs(self, now_ns: int | None = None) -> tuple[float, ...]:
        """What the output pins carry at `now_ns`: the expiration states once the timer expired."""
        written = self.written
        if not self.expired(now_ns):
            return written
        return tuple(
            s if t not in (0, AO_NO_CHANGE) else w for w, s, t in zip(written, self._states, self._types, strict=True)
        )

    def close(self, unlink: bool = False) -> None:
        del self._armed, self._expired, self._timeout, self._reset, self._written, self._states, self._types
        self._mm.close()
        if unlink:
            self.path.unlink(missing_ok=True)


class FakeWatchdogTask:
    """`nidaqmx.system.watchdog.WatchdogTask` on a `FakeDaqDevice` (same method names and arguments)."""

    def __init__(self, device: FakeDaqDevice, task_name: str = "", timeout: float = 10) -> None:
        self.device = device
        self.name = task_name
        self.timeout = float(timeout)

    def cfg_watchdog_ao_expir_states(self, expiration_states: Sequence[Any]) -> list[Any]:
        """Each element has `physical_channel`, `expiration_state` (V) and `output_type`
        (`nidaqmx.constants.WatchdogAOExpirState` or its int value), as `AOExpirationState`."""
        for state in expiration_states:
            output_type = int(getattr(state.output_type, "value", state.output_type))
            if output_type not in (AO_VOLTAGE, AO_CURRENT, AO_NO_CHANGE):
                raise FakeDeviceError(f"{state.physical_channel}: unknown output type {state.output_type!r}")
            self.device.set_expiration(
                self.device.index(state.physical_channel), float(state.expiration_state), output_type
            )
        return list(expiration_states)

    def start(self) -> None:
        self.device.arm(-1 if self.timeout < 0 else round(self.timeout * 1e9))

    def reset_timer(self) -> None:
        self.device.reset_timer()

    @property
    def expired(self) -> bool:
        return self.device.expired()

    def clear_expiration(self) -> None:
        self.device.clear_expiration()

    def stop(self) -> None:
        self.device.disarm()

    def close(self) -> None:
        self.device.disarm()
