"""Time to safe outputs when the loop process is SIGKILLed or SIGSTOPped: guard (sim, fake_daq) and the
fake device's hardware watchdog alone, at 500 Hz and 1 kHz, over repeats.

The loop is the tests' stand-in (test/pam_loop/standin_loop.py: SCHED_FIFO 50, writes, beats on
absolute deadlines); the guard runs with trip_after_s = 2 periods, grace = trip_after_s / 4,
poll_s = period / 4. Per case, median and max over the repeats of:
- last beat -> safe write (the guard's report; the watchdog: last reset -> expiry = its timeout);
- fault -> safe write (the signal sent by this script -> the safe write / the expiry).
A run whose loop was late by the threshold before the fault (the guard already acted) is started
again. Last, per rate: how often one beat a full period late trips the guard with the default
grace (trip_after_s / 4) and with none. Each case's line goes to stderr as it ends; stdout gets the
Markdown table of last beat -> safe write (median / max) and the late-beat counts.

    .venv/bin/python bench/guard_time_to_safe.py --repeats 20
"""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_hw.fake_device import FakeDaqDevice
from test.pam_loop.harness import device_path, start, start_warm

RESTARTS = [0]  # runs started again: the loop was late by the threshold before the fault


def guard_case(tmp: Path, output: str, rate: float, sig: int) -> tuple[float, float]:
    args = ["--rate", str(rate), "--output", output, "--device", str(device_path(tmp))]
    restarts = io.StringIO()
    with contextlib.redirect_stderr(restarts):
        run = start_warm(tmp, *args, warm_s=0.1, attempts=20)
    RESTARTS[0] += restarts.getvalue().count("started again")
    try:
        run.fault(sig)
        run.wait_guard()
        report = run.report()
    finally:
        run.stop()
        run.lifeline_path.unlink(missing_ok=True)
    return report["time_to_safe_s"], (report["safe_ns"] - run.fault_ns) * 1e-9


def watchdog_case(tmp: Path, rate: float) -> tuple[float, float] | None:
    device_file = device_path(tmp)
    run = start(
        tmp, "--rate", str(rate), "--output", "fake_daq", "--device", str(device_file), "--watchdog", "--no-guard"
    )
    try:
        time.sleep(0.2)
        device = FakeDaqDevice.attach(device_file)
        if device.expired():
            return None
        run.fault(signal.SIGKILL)
        run.loop.wait(timeout=5.0)
    finally:
        run.stop()
        run.lifeline_path.unlink(missing_ok=True)
    expiry = device.expiry_ns()
    assert expiry is not None
    _, _, timeout_ns, _ = device.watchdog()
    return timeout_ns * 1e-9, (expiry - run.fault_ns) * 1e-9


def late_case(tmp: Path, rate: float, grace: str) -> str:
    """One beat a period late (tick 100 of 200): 'late' if that beat tripped the guard, 'other' if another
    tick did (the loop late by the threshold), '' if none."""
    args = ["--rate", str(rate), "--late-at", "100", "--finish-at", "200"]
    run = start(tmp, *args, *(["--grace", grace] if grace else []))
    try:
        run.loop.wait(timeout=10.0)
        run.wait_guard()
        tripped = run.lifeline.trip_report
    finally:
        run.stop()
        run.lifeline_path.unlink(missing_ok=True)
    return "" if tripped is None else "late" if tripped.counter == 99 else "other"


def line(name: str, samples: list[tuple[float, float]]) -> str:
    beat = [s[0] * 1e3 for s in samples]
    fault = [s[1] * 1e3 for s in samples]
    return (
        f"{name:34s} n={len(samples):3d}  last beat->safe median {statistics.median(beat):6.3f} max {max(beat):6.3f} ms"
        f"   fault->safe median {statistics.median(fault):6.3f} max {max(fault):6.3f} ms"
    )


COLUMNS = ("sim, SIGKILL", "sim, SIGSTOP", "fake DAQ, SIGKILL", "fake DAQ, SIGSTOP", "device watchdog alone")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--late-only", action="store_true", help="only the one-late-beat runs")
    args = parser.parse_args()
    cells = {} if args.late_only else faults(args.repeats)
    late = late_beats((500.0, 1000.0), args.repeats)
    if cells:
        print(f"last beat -> safe write, median / max over {args.repeats} repeats (ms)\n")
        print("| | " + " | ".join(COLUMNS) + " |\n|---|" + "---|" * len(COLUMNS))
        for rate, row in cells.items():
            print(f"| {rate:.0f} Hz (stale limit {2e3 / rate:.0f} ms) | " + " | ".join(row) + " |")
        print()
    print("\n".join(late))


def cell(samples: list[tuple[float, float]]) -> str:
    beat = [s[0] * 1e3 for s in samples]
    return f"{statistics.median(beat):.2f} / {max(beat):.2f}" if beat else "-"


def faults(repeats: int) -> dict[float, list[str]]:
    """Per rate, the table's cells (COLUMNS); each case's line on stderr as it ends."""
    cells: dict[float, list[str]] = {}
    for rate in (500.0, 1000.0):
        print(f"{rate:.0f} Hz: stale limit {2e3 / rate:.1f} ms, guard threshold {2.5e3 / rate:.2f} ms", file=sys.stderr)
        row = cells[rate] = []
        for output in ("sim", "fake_daq"):
            for sig, name in ((signal.SIGKILL, "SIGKILL"), (signal.SIGSTOP, "SIGSTOP")):
                with tempfile.TemporaryDirectory() as tmp:
                    samples = [guard_case(Path(tmp), output, rate, sig) for _ in range(repeats)]
                text = line(f"  guard {output} {name}", samples) + f"  (started again: {RESTARTS[0]})"
                print(text, file=sys.stderr, flush=True)
                row.append(cell(samples))
                RESTARTS[0] = 0
        with tempfile.TemporaryDirectory() as tmp:
            results = [watchdog_case(Path(tmp), rate) for _ in range(repeats)]
            device_path(Path(tmp)).unlink(missing_ok=True)
        done = [r for r in results if r is not None]
        expired = len(results) - len(done)
        print(
            line("  fake DAQ watchdog alone SIGKILL", done) + f"  (expired before the kill: {expired})", file=sys.stderr
        )
        row.append(cell(done))
    return cells


def late_beats(rates: tuple[float, ...], repeats: int) -> list[str]:
    """Per rate and grace, how often one beat a full period late tripped the guard (lines of text)."""
    lines = []
    for rate in rates:
        for grace, name in (("", "trip_after_s / 4"), ("0", "0")):
            with tempfile.TemporaryDirectory() as tmp:
                outcomes = [late_case(Path(tmp), rate, grace) for _ in range(repeats)]
            lines.append(
                f"- {rate:.0f} Hz, one beat a period late, grace {name}: it tripped the guard in "
                f"{outcomes.count('late')} of {len(outcomes)} runs (another tick did in {outcomes.count('other')})"
            )
            print(lines[-1], file=sys.stderr, flush=True)
    return lines


if __name__ == "__main__":
    main()
