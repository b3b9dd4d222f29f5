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


def main() -> None:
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
    args = parser.parse_args()
    period = 1.0 / args.rate
    if args.fifo > 0:  # as the realtime loop runs: a normal-priority loop on a busy box is late by periods
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
    stale = 2 * period
    lifeline = Lifeline.create(Path(args.lifeline), len(SAFE), SAFE, stale)
    device = watchdog = None
    if args.output == "fake_daq":
        device = FakeDaqDevice.create(Path(args.device), [f"Dev1/{c}" for c in CHANNELS])
        device.write_ao(SAFE)
        if args.watchdog:
            watchdog = FakeWatchdogTask(device, timeout=stale)
            watchdog.cfg_watchdog_ao_expir_states(
                [Expiration(f"Dev1/{c}", v, AO_VOLTAGE) for c, v in zip(CHANNELS, SAFE, strict=True)]
            )
            watchdog.start()
    guard_pid = 0
    if not args.no_guard:
        spec = GuardSpec(
            lifeline=args.lifeline,
            loop_pid=os.getpid(),
            trip_after_s=stale,
            poll_s=args.poll * period,
            output=args.output,
            report=args.report,
            device=args.device,
            device_name="Dev1",
            channels=CHANNELS if device else (),
            safe_volts=SAFE if device else (),
            grace_s=args.grace,
        )
        guard_pid = start_guard(spec).pid
    print(f"ready {guard_pid}", flush=True)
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
            if device is not None:
                device.write_ao(FINAL)
            lifeline.write_outputs(FINAL)
            if watchdog is not None:
                watchdog.close()
            lifeline.finish()
            sys.exit(0)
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
