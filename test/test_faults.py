"""Fault suite over the real graph: a controller killed mid-run, with and without a fallback."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_tools.bag import read_topics

CONFIG = Path(__file__).resolve().parents[1] / "config"


def kill_controller_mid_run(tmp_path: Path, domain: int, *extra: str) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pam_tools.run", str(CONFIG / "single_pam.yaml"), "--controller", "zn_pi",
           "--duration", "6.0", "--out", str(out), "--domain-id", str(domain), "--quiet", "--keep-going",
           "--set", "rig.watchdog.stale_periods=1", "--set", "rig.timing.lockstep_timeout_s=0.3", *extra]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    victim = None
    while victim is None and time.monotonic() < deadline:
        log = out / "logs" / "plant_sim.log"
        if log.exists() and "graph ready" in log.read_text():
            time.sleep(1.0)  # let it run a while
            pattern = f"controller.name:=zn_pi -p controller.result_file:={out}"
            found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True, check=False).stdout.split()
            victim = int(found[0]) if found else None
        time.sleep(0.1)
    assert victim is not None, "controller process not found"
    subprocess.run(["kill", f"-{signal.SIGKILL.value}", str(victim)], check=True)
    stdout, stderr = runner.communicate(timeout=180)
    return out, subprocess.CompletedProcess(cmd, runner.returncode, stdout, stderr)


def applied_sources(out: Path) -> tuple[list[str], np.ndarray, list[str]]:
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/pressure/setpoint"])
    applied = data["/pam/pressure/applied"].messages
    return [m.header.frame_id for m in applied], np.array([m.effort[0] for m in applied]), \
        [m.header.frame_id for m in data["/pam/pressure/setpoint"].messages]


@pytest.mark.graph
def test_killed_controller_watchdog_goes_safe_within_two_periods(tmp_path: Path, ros_domain: int) -> None:
    out, result = kill_controller_mid_run(tmp_path, ros_domain)
    assert result.returncode == 1  # the run completes, and reports the lost controller
    assert "controller zn_pi exited" in result.stderr
    sources, pressures, _ = applied_sources(out)
    last_controlled = max(i for i, s in enumerate(sources) if s == "zn_pi")
    after = sources[last_controlled + 1:]
    assert after and all(s == "watchdog" for s in after)
    # ticks without a command: the first one holds (plant timeout), the second is safe
    first_safe = last_controlled + 1
    assert pressures[first_safe] == 0.0 and np.all(pressures[first_safe:] == 0.0)


@pytest.mark.graph
def test_killed_controller_fallback_takes_over(tmp_path: Path, ros_domain: int) -> None:
    out, result = kill_controller_mid_run(tmp_path, ros_domain, "--standby", "zn_pi_fallback",
                                          "--fallback", "zn_pi_fallback")
    assert result.returncode == 1
    sources, _, _ = applied_sources(out)
    last_controlled = max(i for i, s in enumerate(sources) if s == "zn_pi")
    after = sources[last_controlled + 1:]
    assert "zn_pi_fallback" in after[:3]  # within two periods
    assert after[-1] == "zn_pi_fallback"
