"""The loop process killed or stopped mid-run: its guard brings the rig to the safe outputs within the
rig's stale limit (plus the guard's grace of a quarter of it), on plant_sim and on the fake DAQ device
whose registers and watchdog outlive the process, and says so in the run directory's guard.json."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pam_hw.fake_device import FakeDaqDevice
from pam_interfaces.rig import read_rig_file

CONFIG = Path(__file__).resolve().parents[1] / "config"
PERIOD_S = 0.01  # single_pam.yaml: 100 Hz
STALE_LIMIT_S = 2 * PERIOD_S  # (stale_periods + 1) x period
THRESHOLD_S = STALE_LIMIT_S * 1.25  # the guard's grace: a beat one period late does not trip it
WAKE_MARGIN_S = 0.015  # the guard's own wake-up on this shared 2-core VM (SCHED_FIFO 99, measured < 3 ms)


def loop_pid(out: Path, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = subprocess.run(
            ["pgrep", "-f", f"pam_loop.process.*{out}"], capture_output=True, text=True, check=False
        ).stdout.split()
        if (
            found
            and (out / "logs" / "rig_loop.log").exists()
            and "graph ready" in (out / "logs" / "rig_loop.log").read_text()
        ):
            return int(found[0])
        time.sleep(0.05)
    raise AssertionError("rig_loop did not start its loop")


def run_and_hit(
    out: Path, domain: int, sig: signal.Signals, *extra: str, rig: Path = CONFIG / "single_pam.yaml"
) -> tuple[subprocess.CompletedProcess, int]:
    cmd = [
        sys.executable, "-m", "pam_tools.run.cli", str(rig), "--mode", "realtime",
        "--duration", "30", "--out", str(out), "--domain-id", str(domain), "--quiet", *extra,
    ]  # fmt: skip
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pid = loop_pid(out)
        time.sleep(1.0)  # a second of ticks
        assert not (out / "guard.json").exists(), (out / "guard.json").read_text()  # nothing tripped before
        os.kill(pid, sig)
        stdout, stderr = runner.communicate(timeout=120)
    finally:
        runner.kill()
    return subprocess.CompletedProcess(cmd, runner.returncode, stdout, stderr), pid


@pytest.mark.graph
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_a_dead_or_stopped_loop_is_made_safe_by_its_guard_on_plant_sim(
    tmp_path: Path, ros_domain: int, sig: signal.Signals
) -> None:
    out = tmp_path / "run"
    done, pid = run_and_hit(out, ros_domain, sig)
    lifeline_path = Path("/dev/shm") / f"pam_loop_{pid}.lifeline"
    try:
        assert done.returncode == 1 and "rig_loop exited with code -9" in done.stderr, done.stderr
        report = json.loads((out / "guard.json").read_text())
        assert not lifeline_path.exists()  # pam-run removed it once the run was over
    finally:
        lifeline_path.unlink(missing_ok=True)
    assert report["output"] == "sim"
    if sig == signal.SIGSTOP:
        assert report["killed_loop"]  # a stopped loop is killed before the safe write: it cannot wake and write
    assert report["reason"] in (("stall",) if sig == signal.SIGSTOP else ("stall", "loop died", "pipe EOF"))
    assert report["time_to_safe_s"] <= THRESHOLD_S + WAKE_MARGIN_S, report
    if sig == signal.SIGSTOP:
        assert report["time_to_safe_s"] > STALE_LIMIT_S  # not before the limit: one late period is no stall


@pytest.mark.graph
def test_a_killed_loop_leaves_the_fake_daq_device_at_its_safe_volts(tmp_path: Path, ros_domain: int) -> None:
    device_file = Path("/dev/shm") / f"pam_test_device_{os.getpid()}_{ros_domain}"
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"] |= {"backend": "fake", "fake_device": str(device_file)}
    rig = tmp_path / "single_pam_fake_device.yaml"
    rig.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    out = tmp_path / "run"
    try:
        done, pid = run_and_hit(out, ros_domain, signal.SIGKILL, "--plant", "daq", rig=rig)
        Path("/dev/shm", f"pam_loop_{pid}.lifeline").unlink(missing_ok=True)
        assert done.returncode == 1 and "rig_loop exited with code -9" in done.stderr, done.stderr
        report = json.loads((out / "guard.json").read_text())
        device = FakeDaqDevice.attach(device_file)
        assert device.outputs() == (0.0,)  # single_pam.yaml: 0 Pa is 0 V on ao0
    finally:
        device_file.unlink(missing_ok=True)
    assert report["time_to_safe_s"] <= THRESHOLD_S + WAKE_MARGIN_S, report
