"""A stand-in for the one-process loop: creates a lifeline, starts the guard, writes and beats at a rate.

Run as a child by the guard tests and `bench/guard_time_to_safe.py`; prints one line
`ready <guard pid>` once the guard watches, then ticks on absolute deadlines (each tick:
write the outputs, kick the fake device's watchdog, beat) until it is killed, `--finish-at`
(safe outputs, `finish()`, exit 0) or `--max-s` (exit 3 without finishing: the guard trips).
`--segfault-at N`: tick N dies by SIGSEGV. `--late-at N`: tick N sleeps `--late-periods` (1) extra
periods before writing and beating.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
from pathlib import Path

from pam_hw.fake_device import AO_VOLTAGE, FakeDaqDevice, FakeDeviceError, FakeWatchdogTask
from pam_loop.guard import GuardSpec, start_guard
from pam_loop.lifeline import Lifeline

CHANNELS = ("ao0", "ao1")
RUNNING = (6.0, 7.0)  # volts / register values while the loop runs
SAFE = (1.0, 2.0)  # the guard's safe values (and the watchdog's expiration states)
FINAL = (1.5, 2.5)  # what the loop itself writes before `finish()`: the guard must leave it


class Expiration:
    """The fields of nidaqmx's AOExpirationState."""

    def __init__(self, physical_channel: str, expiration_state: float, output_type: int) -> None:
        self.physical_channel, self.expiration_state, self.output_type = physical_channel, expiration_state, output_type


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    parser.add_argument("--lifeline", required=True)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--output", default="sim", choices=("sim", "fake_daq"))
    parser.add_argument("--device", default="")
    parser.add_argument("--watchdog", action="store_true", help="arm the fake device's watchdog (timeout 2 periods)")
    parser.add_argument("--no-guard", action="store_true")
    parser.add_argument("--grace", type=float, default=None)
    parser.add_argument("--poll", type=float, default=0.25, help="poll_s in periods")
    parser.add_argument("--report", default="")
    parser.add_argument("--late-at", type=int, default=-1)
    parser.add_argument("--late-periods", type=float, default=1.0)
    parser.add_argument("--segfault-at", type=int, default=-1, help="tick at which to read address 0")
    parser.add_argument("--finish-at", type=int, default=-1)
    parser.add_argument("--fifo", type=int, default=50, help="SCHED_FIFO priority of the loop (0 = normal)")
    parser.add_argument("--max-s", type=float, default=20.0)
    return parser.parse_args()


def open_device(args: argparse.Namespace, stale: float) -> tuple[FakeDaqDevice | None, FakeWatchdogTask | None]:
    """With `--output fake_daq`: the fake device at its safe values, and with `--watchdog` its armed watchdog."""
    if args.output != "fake_daq":
        return None, None
    device = FakeDaqDevice.create(Path(args.device), [f"Dev1/{c}" for c in CHANNELS])
    device.write_ao(SAFE)
    if not args.watchdog:
        return device, None
    watchdog = FakeWatchdogTask(device, timeout=stale)
    watchdog.cfg_watchdog_ao_expir_states(
        [Expiration(f"Dev1/{c}", v, AO_VOLTAGE) for c, v in zip(CHANNELS, SAFE, strict=True)]
    )
    watchdog.start()
    return device, watchdog


def guard(args: argparse.Namespace, period: float, stale: float, with_device: bool) -> int:
    """The guard's pid (0 with `--no-guard`)."""
    if args.no_guard:
        return 0
    spec = GuardSpec(
        lifeline=args.lifeline,
        loop_pid=os.getpid(),
        trip_after_s=stale,
        poll_s=args.poll * period,
        output=args.output,
        report=args.report,
        device=args.device,
        device_name="Dev1",
        channels=CHANNELS if with_device else (),
        safe_volts=SAFE if with_device else (),
        grace_s=args.grace,
    )
    return start_guard(spec).pid


def finish(lifeline: Lifeline, device: FakeDaqDevice | None, watchdog: FakeWatchdogTask | None) -> None:
    """The loop's own last outputs, then `finish()`; exit 0."""
    if device is not None:
        device.write_ao(FINAL)
    lifeline.write_outputs(FINAL)
    if watchdog is not None:
        watchdog.close()
    lifeline.finish()
    sys.exit(0)


def main() -> None:
    args = parse_args()
    period = 1.0 / args.rate
    if args.fifo > 0:  # as the realtime loop runs: a normal-priority loop on a busy box is late by periods
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
    stale = 2 * period
    lifeline = Lifeline.create(Path(args.lifeline), len(SAFE), SAFE, stale)
    device, watchdog = open_device(args, stale)
    print(f"ready {guard(args, period, stale, device is not None)}", flush=True)
    deadline = time.monotonic()
    end = deadline + args.max_s
    tick = 0
    while deadline < end:
        deadline += period
        time.sleep(max(deadline - time.monotonic(), 0.0))
        tick += 1
        if tick == args.late_at:
            time.sleep(args.late_periods * period)
        if tick == args.segfault_at:
            ctypes.string_at(0)  # SIGSEGV, as a crash in a C extension
        if tick == args.finish_at:
            finish(lifeline, device, watchdog)
        if device is not None:
            try:
                device.write_ao(RUNNING)
            except FakeDeviceError as err:  # late by the watchdog's timeout: the device expired
                print(f"stand-in: {err}", file=sys.stderr)
                sys.exit(4)
        if watchdog is not None:
            watchdog.reset_timer()
        lifeline.beat(RUNNING)
    sys.exit(3)


if __name__ == "__main__":
    main()
