"""The guard against a stand-in loop process: SIGKILL, SIGSTOP, Ctrl-C to its group, a late beat, finish().

Time to safe = the guard's safe write minus the loop's last beat (CLOCK_MONOTONIC in both).
Bounds: a death is seen on the pipe once the kernel has torn the process down (1.5-3 ms here),
and its heartbeat stops at once, so its bound is the stall threshold plus MARGIN_S for the guard's
own wake-up and write on this shared 2-core VM; a stall trips at the threshold (trip_after_s +
grace, 2.5 periods) plus MARGIN_S. The measured figures: `bench/guard_time_to_safe.py`.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from pam_hw.fake_device import FakeDaqDevice
from pam_loop.guard import GuardSpec, GuardStartError, start_guard
from pam_loop.lifeline import GUARD_DONE, GUARD_TRIPPED, Lifeline
from test.pam_loop.harness import Run, device_path, start, start_warm
from test.pam_loop.standin_loop import FINAL, RUNNING, SAFE

MARGIN_S = 0.002  # the guard's wake-up + write under load beside, on top of the threshold


@pytest.fixture
def runs(tmp_path: Path) -> Iterator[list[Run]]:
    """Runs started by a test: stopped (and their shared-memory files removed) whatever happens."""
    started: list[Run] = []
    yield started
    for run in started:
        run.stop()
        run.lifeline_path.unlink(missing_ok=True)
    device_path(tmp_path).unlink(missing_ok=True)


def threshold(rate: float) -> float:
    return 2.5 / rate  # trip_after_s = 2 periods, grace = trip_after_s / 4


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_sigkill_of_the_loop_makes_the_registers_safe(rate: float, tmp_path: Path, runs: list[Run]) -> None:
    run = start_warm(tmp_path, "--rate", str(rate))
    runs.append(run)
    assert run.lifeline.outputs == RUNNING
    run.fault(signal.SIGKILL)
    assert run.wait_guard() == GUARD_TRIPPED
    report = run.report()
    # the kernel closes a killed process's pipe only after tearing down its memory (1.5-3 ms for this
    # small stand-in on this VM): at 1 kHz the heartbeat's age often passes the threshold first
    assert report["reason"] in ("pipe EOF", "loop died", "stall")
    assert run.lifeline.outputs == SAFE
    assert 0.0 < report["time_to_safe_s"] <= threshold(rate) + MARGIN_S
    assert (report["safe_ns"] - run.fault_ns) * 1e-9 <= threshold(rate) + MARGIN_S


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_sigstop_of_the_loop_is_a_stall_the_guard_kills_then_makes_safe(
    rate: float, tmp_path: Path, runs: list[Run]
) -> None:
    run = start_warm(tmp_path, "--rate", str(rate))
    runs.append(run)
    run.fault(signal.SIGSTOP)
    assert run.wait_guard() == GUARD_TRIPPED
    assert run.loop.wait(timeout=5.0) == -signal.SIGKILL
    report = run.report()
    assert report["reason"] == "stall"
    assert report["killed_loop"]
    assert run.lifeline.outputs == SAFE
    assert threshold(rate) < report["time_to_safe_s"] <= threshold(rate) + MARGIN_S


def test_a_segfault_of_the_loop_makes_the_registers_safe(tmp_path: Path, runs: list[Run]) -> None:
    """A run in which the guard killed the loop before its crash (this VM's lateness) is repeated, at most 3 times."""
    for _ in range(3):
        run = start(tmp_path, "--rate", "1000", "--segfault-at", "300")
        runs.append(run)
        assert run.wait_guard() == GUARD_TRIPPED
        if run.loop.wait(timeout=5.0) != -signal.SIGKILL:
            break
    assert run.loop.returncode == -signal.SIGSEGV
    assert run.lifeline.outputs == SAFE
    report = run.report()
    assert report["counter"] == 299
    assert report["time_to_safe_s"] <= threshold(1000.0) + MARGIN_S


def test_ctrl_c_to_the_loops_group_does_not_reach_the_guard(tmp_path: Path, runs: list[Run]) -> None:
    """The terminal's SIGINT goes to the loop's process group: the loop ends, the guard (own session) acts."""
    run = start_warm(tmp_path, "--rate", "500")
    runs.append(run)
    os.killpg(run.loop.pid, signal.SIGINT)
    assert run.wait_guard() == GUARD_TRIPPED
    assert run.loop.wait(timeout=5.0) != 0
    assert run.lifeline.outputs == SAFE


def run_to_finish(tmp_path: Path, runs: list[Run], *args: str) -> Run:
    """The stand-in run until its `finish()`; a run the guard stopped for this VM's lateness on a tick the
    test did not make late (see `start_warm`) is repeated, at most three times."""
    late = int(args[args.index("--late-at") + 1]) if "--late-at" in args else -1
    for _ in range(3):
        run = start(tmp_path, *args)
        runs.append(run)
        run.loop.wait(timeout=10.0)
        run.wait_guard()
        tripped = run.lifeline.trip_report
        if tripped is None:
            return run
        assert tripped.counter != late - 1, f"the one late beat tripped the guard: {tripped}"
    raise AssertionError(f"3 runs in a row were late by the threshold on other ticks (last: {tripped})")


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_one_beat_a_period_late_does_not_trip(rate: float, tmp_path: Path, runs: list[Run]) -> None:
    """The beat after tick `late` - 1 comes two periods (plus the sleep's overshoot) after it: no trip."""
    late, finish = int(0.1 * rate), int(0.2 * rate)
    run = run_to_finish(tmp_path, runs, "--rate", str(rate), "--late-at", str(late), "--finish-at", str(finish))
    assert run.lifeline.guard_state == GUARD_DONE
    assert run.loop.returncode == 0
    assert run.lifeline.outputs == FINAL
    assert not run.report_path.exists()


def test_a_beat_two_periods_late_trips(tmp_path: Path, runs: list[Run]) -> None:
    """The tolerance is for one late period only: a beat two periods late (age 3 periods) is a stall."""
    run = start(tmp_path, "--rate", "500", "--late-at", "150", "--late-periods", "2", "--finish-at", "300")
    runs.append(run)
    assert run.wait_guard() == GUARD_TRIPPED
    assert run.loop.wait(timeout=5.0) == -signal.SIGKILL
    report = run.report()
    assert report["reason"] == "stall"
    assert report["counter"] == 149
    assert threshold(500.0) < report["time_to_safe_s"] <= threshold(500.0) + MARGIN_S


def test_finish_ends_the_guard_without_a_write(tmp_path: Path, runs: list[Run]) -> None:
    run = run_to_finish(tmp_path, runs, "--rate", "1000", "--finish-at", "200")
    assert run.loop.returncode == 0
    assert run.lifeline.guard_state == GUARD_DONE
    assert run.lifeline.outputs == FINAL
    assert run.lifeline.state == "finished"
    assert not run.report_path.exists()


@pytest.mark.parametrize("rate", [500.0, 1000.0])
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_guard_makes_the_fake_daq_outputs_safe(rate: float, sig: int, tmp_path: Path, runs: list[Run]) -> None:
    device = device_path(tmp_path)
    run = start_warm(tmp_path, "--rate", str(rate), "--output", "fake_daq", "--device", str(device))
    runs.append(run)
    assert FakeDaqDevice.attach(device).outputs() == RUNNING
    run.fault(sig)
    assert run.wait_guard() == GUARD_TRIPPED
    report = run.report()
    assert report["output"] == "fake_daq"
    assert report["note"] == ""
    assert FakeDaqDevice.attach(device).outputs() == SAFE
    assert report["time_to_safe_s"] <= threshold(rate) + MARGIN_S


def test_the_guard_runs_at_sched_fifo_when_allowed(tmp_path: Path, runs: list[Run]) -> None:
    """Root here: SCHED_FIFO 99 is granted (elsewhere the guard logs the refusal and runs on)."""
    run = start(tmp_path, "--rate", "500")
    runs.append(run)
    assert os.sched_getscheduler(run.guard_pid) == os.SCHED_FIFO
    assert os.sched_getparam(run.guard_pid).sched_priority == 99
    assert os.getsid(run.guard_pid) == run.guard_pid != os.getsid(run.loop.pid)


def test_spec_errors_are_one_line(tmp_path: Path) -> None:
    lifeline = Lifeline.create(tmp_path / "l", 1, [0.0], 0.002)
    base = {"lifeline": str(lifeline.path), "loop_pid": 1, "trip_after_s": 0.002, "poll_s": 0.0005}
    with pytest.raises(GuardStartError, match="output: 'daq'"):
        start_guard(GuardSpec(**base, output="daq"))
    with pytest.raises(GuardStartError, match="needs device and channels"):
        start_guard(GuardSpec(**base, output="fake_daq"))
    with pytest.raises(GuardStartError, match="created by pid"):
        start_guard(GuardSpec(**base))


def test_nidaqmx_output_without_a_driver_is_refused_at_start(tmp_path: Path) -> None:
    """No NI-DAQmx on this machine: the guard says so before the loop relies on it."""
    lifeline = Lifeline.create(tmp_path / "l", 1, [0.0], 0.002)
    spec = GuardSpec(
        lifeline=str(lifeline.path),
        loop_pid=os.getpid(),
        trip_after_s=0.002,
        poll_s=0.0005,
        output="nidaqmx",
        device="Dev1",
        channels=("ao0",),
        safe_volts=(1.0,),
    )
    with pytest.raises(GuardStartError, match="NI-DAQmx"):
        start_guard(spec)
