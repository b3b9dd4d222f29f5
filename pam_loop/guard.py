"""`rig_guard`: a small process that brings the rig to safe outputs when the loop process dies or stalls.

The loop starts it with `start_guard(spec)` and beats its `Lifeline` once per tick. The guard
runs in its own session (a Ctrl-C to the loop's process group does not reach it, SIGINT is
ignored), and sleeps in `select` on three things:
- the read end of a pipe whose write end only the loop holds: EOF when the loop dies (SIGKILL,
  segfault, any exit), once the kernel has closed its descriptors, which it does after tearing
  down its memory (measured on this VM: 1.5-3 ms for a bare Python process, about 9 ms with numpy
  imported), so for a large process the heartbeat check below usually comes first;
- a pidfd of the loop: readable once the loop process has exited (covers a write end that a
  forked child inherited);
- a timeout: at most `poll_s`, and never past the moment the heartbeat's age would exceed the
  trip threshold.

Death -> safe outputs at once. Heartbeat age > trip_after_s + grace_s (a stall: SIGSTOP, a hung
law, a GIL deadlock) -> SIGKILL the loop first (so it cannot wake up and write again), then safe.
The stall check is armed by the loop's first beat: before it the outputs are still the safe
values the loop wrote at start. `grace_s` (default trip_after_s / 4, half a period at the shipped
stale limit of two periods) is the tolerance for a beat that comes one full period late: such a
beat arrives at an age of two periods plus the loop's own wake-up latency, so a threshold of
exactly two periods would trip on it about every other time (measured: 12-16 of 20 runs at 500 Hz
and at 1 kHz with grace 0, none of 20 with the default; `bench/guard_time_to_safe.py`).

Output paths (`GuardSpec.output`):
- `sim`: the safe values go into the lifeline's output registers (the simulated valve commands
  that outlive the loop; the simulation itself dies with it);
- `fake_daq`: the `pam_hw.fake_device` AO registers of channels `device/ch` (a device whose
  watchdog already expired refuses the write: its outputs are at the expiration states already);
- `nidaqmx`: the guard opens its own AO task on `device/ch` at start (no reservation until the
  write) and writes the safe volts once the loop is dead, so the driver has released its task.

After acting it writes its report (JSON: reason, time from the last beat to the safe write,
counter at trip) and exits 1; after the loop's `finish()` it exits 0 without writing; a spec or
start-up error is one line on stdout ("error: ...") and exit 2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from pam_loop.lifeline import (
    GUARD_DONE,
    GUARD_WATCHING,
    TRIP_DIED,
    TRIP_PIPE_EOF,
    TRIP_REASONS,
    TRIP_STALL,
    Lifeline,
)

OUTPUT_KINDS = ("sim", "fake_daq", "nidaqmx")
READY = "watching"
EXIT_FINISHED, EXIT_TRIPPED, EXIT_ERROR = 0, 1, 2


class GuardStartError(RuntimeError):
    """The guard refused its spec or could not set up its output path."""


@dataclass(frozen=True, kw_only=True)
class GuardSpec:
    """What the guard watches and how it makes the rig safe (JSON round trip: `to_json`/`from_json`)."""

    lifeline: str
    loop_pid: int
    trip_after_s: float  # the rig's stale limit, (stale_periods + 1) x period
    poll_s: float  # longest sleep between checks, e.g. period / 4
    output: str = "sim"  # sim | fake_daq | nidaqmx
    report: str = ""  # JSON report path ('' = none)
    device: str = ""  # fake_daq: the device file; nidaqmx: the device name, e.g. Dev1
    device_name: str = ""  # fake_daq: the device's name in its channels (Dev1 -> "Dev1/ao0")
    channels: tuple[str, ...] = ()  # AO physical channels, e.g. ("ao0", "ao1")
    safe_volts: tuple[float, ...] = ()  # per channel
    grace_s: float | None = None  # tolerance over trip_after_s (None: trip_after_s / 4)
    priority: int = 99  # SCHED_FIFO priority of the guard (0 = do not ask)
    pipe_fd: int = -1  # set by start_guard: the guard's end of the death pipe

    @property
    def threshold_s(self) -> float:
        return self.trip_after_s + (self.trip_after_s / 4 if self.grace_s is None else self.grace_s)

    def validate(self) -> None:
        if self.output not in OUTPUT_KINDS:
            raise GuardStartError(f"GuardSpec.output: {self.output!r}, expected one of {', '.join(OUTPUT_KINDS)}")
        if not self.trip_after_s > 0.0 or not self.poll_s > 0.0:
            raise GuardStartError(
                f"GuardSpec: trip_after_s and poll_s must be > 0 ({self.trip_after_s}, {self.poll_s})"
            )
        if self.grace_s is not None and self.grace_s < 0.0:
            raise GuardStartError(f"GuardSpec.grace_s: {self.grace_s} < 0")
        if self.output != "sim":
            if not self.device or not self.channels:
                raise GuardStartError(f"GuardSpec: output {self.output} needs device and channels")
            if len(self.safe_volts) != len(self.channels):
                raise GuardStartError(
                    f"GuardSpec.safe_volts: {len(self.safe_volts)} values for {len(self.channels)} channels"
                )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self))

    @classmethod
    def from_json(cls, text: str) -> GuardSpec:
        data = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise GuardStartError(f"GuardSpec: unknown field(s) {sorted(unknown)}")
        data["channels"] = tuple(data.get("channels", ()))
        data["safe_volts"] = tuple(float(v) for v in data.get("safe_volts", ()))
        try:
            return cls(**data)
        except TypeError as err:
            raise GuardStartError(f"GuardSpec: {err}") from None


def spec_path(spec: GuardSpec) -> Path:
    return Path(f"{spec.lifeline}.guard.json")


def start_guard(spec: GuardSpec, timeout_s: float = 10.0) -> subprocess.Popen[bytes]:
    """Spawn the guard for this (the loop's) process; return once it watches, else raise its error.

    The write end of the death pipe stays open in this process for its whole life (it is not
    inheritable, so children started with subprocess do not hold it)."""
    spec.validate()
    read_end, write_end = os.pipe()
    path = spec_path(spec)
    path.write_text(dataclasses.replace(spec, pipe_fd=read_end).to_json())
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "pam_loop.guard", str(path)],
            pass_fds=(read_end,),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            start_new_session=True,
        )
    finally:
        os.close(read_end)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline().decode(errors="replace").strip() if ready else ""
    if not line.startswith(READY):
        if not ready:
            proc.kill()
        proc.wait(timeout=5.0)
        os.close(write_end)
        raise GuardStartError(f"rig_guard: {line or f'no answer in {timeout_s} s'} (exit {proc.returncode})")
    proc.stdout.close()
    _OPEN_WRITE_ENDS.append(write_end)
    return proc


_OPEN_WRITE_ENDS: list[int] = []  # kept open until this process ends: their closing is the death signal


class Output(Protocol):
    kind: str

    def write_safe(self) -> str:
        """Write the safe values; a note ('' when written as asked)."""
        ...


class SimOutput:
    kind = "sim"

    def __init__(self, lifeline: Lifeline) -> None:
        self.lifeline = lifeline

    def write_safe(self) -> str:
        self.lifeline.write_outputs(self.lifeline.safe)
        return ""


class FakeDaqOutput:
    kind = "fake_daq"

    def __init__(self, spec: GuardSpec) -> None:
        from pam_hw.fake_device import FakeDaqDevice

        self.device = FakeDaqDevice.attach(Path(spec.device))
        prefix = f"{spec.device_name}/" if spec.device_name else ""
        self.indices = [self.device.index(f"{prefix}{c}") for c in spec.channels]
        self.volts = spec.safe_volts

    def write_safe(self) -> str:
        from pam_hw.fake_device import FakeDeviceError

        values = list(self.device.written)
        for i, v in zip(self.indices, self.volts, strict=True):
            values[i] = v
        try:
            self.device.write_ao(values)
        except FakeDeviceError:
            return "device watchdog expired: the outputs are at its expiration states"
        return ""


class NidaqmxOutput:
    kind = "nidaqmx"

    def __init__(self, spec: GuardSpec) -> None:
        try:
            import nidaqmx
        except ImportError as err:
            raise GuardStartError(f"the nidaqmx package is not installed: {err}") from None
        self.errors = nidaqmx.errors
        self.volts = list(spec.safe_volts)
        try:
            self.task = nidaqmx.Task()
            for channel in spec.channels:
                self.task.ao_channels.add_ao_voltage_chan(f"{spec.device}/{channel}")
        except (nidaqmx.errors.DaqNotFoundError, nidaqmx.errors.DaqError, OSError) as err:
            raise GuardStartError(f"nidaqmx device {spec.device}: {err}") from None

    def write_safe(self) -> str:
        deadline = time.monotonic() + 1.0
        while True:
            try:
                self.task.write(self.volts if len(self.volts) > 1 else self.volts[0], auto_start=True)
                return ""
            except self.errors.DaqError as err:  # the driver may not have released the dead loop's task yet
                if time.monotonic() > deadline:
                    return f"AO write failed: {err}"
                time.sleep(0.001)


def log(message: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        print(f"rig_guard[{os.getpid()}]: {message}", file=sys.stderr, flush=True)


def raise_priority(priority: int) -> str:
    """SCHED_FIFO for the guard (it sleeps nearly always); refused -> a log line, and on it runs."""
    if priority <= 0:
        return "other"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        log(f"SCHED_FIFO {priority} refused ({err.strerror}): runs at normal priority")
        return "other"
    return f"fifo{priority}"


class Guard:
    """The watching loop; `run()` returns the exit code."""

    def __init__(self, spec: GuardSpec) -> None:
        spec.validate()
        self.spec = spec
        self.lifeline = Lifeline.attach(Path(spec.lifeline))
        if self.lifeline.loop_pid != spec.loop_pid:
            raise GuardStartError(f"{spec.lifeline}: created by pid {self.lifeline.loop_pid}, not {spec.loop_pid}")
        try:
            self.pidfd = os.pidfd_open(spec.loop_pid)
        except ProcessLookupError:
            raise GuardStartError(f"loop pid {spec.loop_pid} does not exist") from None
        self.output = self._output()
        self.threshold_ns = round(spec.threshold_s * 1e9)
        self.fds = [self.pidfd] + ([spec.pipe_fd] if spec.pipe_fd >= 0 else [])

    def _output(self) -> Output:
        if self.spec.output == "sim":
            return SimOutput(self.lifeline)
        if self.spec.output == "fake_daq":
            return FakeDaqOutput(self.spec)
        return NidaqmxOutput(self.spec)

    def _finished(self) -> bool:
        return self.lifeline.finished

    def _dead(self, timeout_s: float = 0.0) -> bool:
        return bool(select.select([self.pidfd], [], [], timeout_s)[0])

    def run(self) -> int:
        poll_ns = round(self.spec.poll_s * 1e9)
        lifeline, fds, clock, wait = self.lifeline, self.fds, time.monotonic_ns, select.select
        while True:
            if self._finished():
                lifeline.set_guard(GUARD_DONE)
                return EXIT_FINISHED
            now = clock()
            counter, last_beat = lifeline.counter, lifeline.last_beat_ns
            deadline = last_beat + self.threshold_ns
            if counter > 0 and now > deadline:
                return self.act(TRIP_STALL, now, (counter, last_beat))
            sleep_ns = min(poll_ns, deadline - now + 1000) if counter > 0 else poll_ns  # wake at the deadline
            ready = wait(fds, [], [], max(sleep_ns, 0) * 1e-9)[0]
            if not ready or self._finished():  # the loop's clean end came with its exit
                continue
            if self.pidfd in ready:
                return self.act(TRIP_DIED, clock())
            if not os.read(self.spec.pipe_fd, 64):
                return self.act(TRIP_PIPE_EOF, clock())

    def act(self, reason: int, detected_ns: int, seen: tuple[int, int] | None = None) -> int:
        """Safe outputs; `seen` = (counter, last beat ns) the stall was decided on (a death: read now)."""
        counter, last_beat = seen or (self.lifeline.counter, self.lifeline.last_beat_ns)
        killed = reason != TRIP_DIED and not self._dead()
        if killed:
            with contextlib.suppress(ProcessLookupError):
                signal.pidfd_send_signal(self.pidfd, signal.SIGKILL)
        if self.output.kind == "nidaqmx":
            self._dead(2.0)  # the driver releases the loop's tasks when its process is gone
        note = self.output.write_safe()
        safe_ns = time.monotonic_ns()
        time_to_safe_s = (safe_ns - last_beat) * 1e-9
        if killed and self._dead(1.0):
            self.output.write_safe()  # in case the dying loop wrote between SIGKILL and its end
        beats_after = self.lifeline.counter - counter  # a stalled loop that beat again before the SIGKILL landed
        self.lifeline.record_trip(reason, detected_ns, safe_ns, counter, last_beat)
        report = {
            "reason": TRIP_REASONS[reason],
            "output": self.output.kind,
            "time_to_safe_s": time_to_safe_s,
            "detect_s": (detected_ns - last_beat) * 1e-9,
            "counter": counter,
            "killed_loop": killed,
            "beats_after_trip": beats_after,
            "trip_after_s": self.spec.trip_after_s,
            "threshold_s": self.spec.threshold_s,
            "last_beat_ns": last_beat,
            "detected_ns": detected_ns,
            "safe_ns": safe_ns,
            "note": note,
        }
        if self.spec.report:
            with contextlib.suppress(OSError):
                Path(self.spec.report).write_text(json.dumps(report, indent=1) + "\n")
        log(
            f"{TRIP_REASONS[reason]} (pid {self.spec.loop_pid}{', SIGKILLed' if killed else ''}): "
            f"safe {self.output.kind} outputs {time_to_safe_s * 1e3:.3f} ms after the last beat "
            f"(tick {counter}){'; ' + note if note else ''}"
        )
        return EXIT_TRIPPED


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        if len(args) != 1:
            raise GuardStartError("usage: rig_guard SPEC_JSON_PATH")
        spec = GuardSpec.from_json(Path(args[0]).read_text())
        Path(args[0]).unlink(missing_ok=True)  # read once; the lifeline stays the loop's to remove
        guard = Guard(spec)
    except (GuardStartError, OSError, ValueError, RuntimeError) as err:
        print(f"error: {err}", flush=True)
        raise SystemExit(EXIT_ERROR) from None
    sched = raise_priority(spec.priority)
    guard.lifeline.set_guard(GUARD_WATCHING, os.getpid())
    print(f"{READY} pid={spec.loop_pid} threshold_s={spec.threshold_s:.6f} sched={sched}", flush=True)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())  # the loop stopped reading: nothing more goes to that pipe
    raise SystemExit(guard.run())


if __name__ == "__main__":
    main()
