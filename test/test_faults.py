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


@pytest.mark.graph
def test_malformed_and_insane_setpoints_are_never_applied(tmp_path: Path, ros_domain: int) -> None:
    """NaN, inf, negative, huge, wrong names and wrong lengths, injected over DDS into a live run."""
    import math

    import rclpy
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_interfaces.ros_support import STREAM_QOS

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pam_tools.run", str(CONFIG / "single_pam.yaml"), "--controller", "zn_pi",
           "--duration", "6.0", "--out", str(out), "--domain-id", str(ros_domain), "--quiet"]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node("intruder")
    pub = node.create_publisher(JointState, "/pam/pressure/setpoint", STREAM_QOS)
    bad_values = [math.nan, math.inf, -math.inf, -1e9, 1e12]
    sent = 0
    try:
        deadline = time.monotonic() + 60.0
        while runner.poll() is None and time.monotonic() < deadline and sent < 60:
            if pub.get_subscription_count() >= 2:  # regulator and recorder
                value = bad_values[sent % len(bad_values)]
                for names, efforts in ((["muscle"], [value]), (["wrong"], [1e5]), (["muscle", "x"], [1e5, 1e5])):
                    msg = messages.pressures_msg(time.time_ns() % 10**9, names, efforts, "zn_pi")
                    pub.publish(msg)
                    sent += 1
            time.sleep(0.05)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 0, stderr
    assert sent >= 30
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/diagnostics"])
    applied = np.array([m.effort[0] for m in data["/pam/pressure/applied"].messages])
    assert np.all(np.isfinite(applied)) and applied.min() >= 0.0 and applied.max() <= 6e5
    regulator = [{kv.key: kv.value for kv in s.values} for a in data["/diagnostics"].messages for s in a.status
                 if s.name == "regulator"]
    last = regulator[-1]
    rejected = int(last["rejected_nonfinite"]) + int(last["malformed"]) + int(last["rejected_out_of_order"])
    assert rejected > 0
