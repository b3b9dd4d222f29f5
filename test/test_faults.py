"""Fault suite over the real graph: a controller or the plant stopped mid-run, bad setpoints injected."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_tools.bags.bag import read_topics

CONFIG = Path(__file__).resolve().parents[1] / "config"


TRIALS = int(os.environ.get("PAM_FAULT_TRIALS", "3"))  # kill trials per variant; more: PAM_FAULT_TRIALS=20


INJECTOR_ROLE = "fault_injector"
# the other shipped rigs over DDS (about 8 s each on an idle machine): PAM_FAULT_RIGS=all ./test.sh -k every_rig;
# by default their time to safe is checked in-process (test/pam_control/test_regulator.py), single_pam over DDS here
OTHER_RIGS = (
    ("ankle", "dual_pam_arm", "cylinder_force", "single_pam_horizontal")
    if os.environ.get("PAM_FAULT_RIGS") == "all"
    else tuple(os.environ.get("PAM_FAULT_RIGS", "").split(","))
)


def wait_for_sim_time(runner: subprocess.Popen, t_s: float, timeout_s: float = 60.0) -> float:
    """Block until the run's /clock reaches `t_s` (sim s); the sim time seen, or -1 if the run ended first.

    The run is started with `--wait-for fault_injector`: its plant holds the first tick until this
    node has matched /clock and said graph_ready, so no discovery delay can make it miss the run."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from pam_interfaces import topics
    from pam_ros.qos import LATCHED_QOS

    seen = [-1.0]
    rclpy.init()
    node = rclpy.create_node("fault_injector")
    clock = node.create_subscription(
        Clock,
        "/clock",
        lambda m: seen.__setitem__(0, m.clock.sec + m.clock.nanosec * 1e-9),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    ready = node.create_publisher(String, topics.resolve("/pam", topics.GRAPH_READY), LATCHED_QOS)
    announced = False
    deadline = time.monotonic() + timeout_s
    try:
        while seen[0] < t_s and runner.poll() is None and time.monotonic() < deadline:
            if not announced and clock.get_publisher_count() >= 1:
                ready.publish(String(data=INJECTOR_ROLE))
                announced = True
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return seen[0] if seen[0] >= t_s else -1.0


def kill_controller_at(
    tmp_path: Path,
    domain: int,
    kill_at_s: float,
    *extra: str,
    rig: str = "single_pam",
    controller: str = "pid",
    duration_s: float = 6.0,
    lockstep_timeout_s: float = 0.3,
) -> tuple[Path, subprocess.CompletedProcess]:
    """SIGKILL the active controller once sim time passes `kill_at_s`; the finished run.

    The rig's own `watchdog.stale_periods` (no override): the time to safe is the rig's promise."""
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / f"{rig}.yaml"),
        "--controller",
        controller,
        "--duration",
        str(duration_s),
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        "--quiet",
        "--keep-going",
        "--set",
        f"rig.timing.lockstep_timeout_s={lockstep_timeout_s}",
        "--wait-for",
        INJECTOR_ROLE,
        *extra,
    ]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert wait_for_sim_time(runner, kill_at_s) >= kill_at_s, "the run never reached the kill time"
    pattern = f"controller.name:={controller} -p controller.result_file:={out}"
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True, check=False).stdout.split()
    assert found, "controller process not found"
    subprocess.run(["kill", f"-{signal.SIGKILL.value}", found[0]], check=True)
    stdout, stderr = runner.communicate(timeout=180)
    return out, subprocess.CompletedProcess(cmd, runner.returncode, stdout, stderr)


def kill_time(trial: int) -> float:
    """Each trial kills at another phase of the step scenario (rising, settled, falling)."""
    return 1.0 + 0.73 * trial % 4.0


def assert_verdict(stderr: str, controller: str, held: int, fallback: str = "0") -> None:
    """pam-run's one line on the share: the killed controller drove less than 99 % of the steady-state ticks."""
    verdict = (
        rf"pam-run: the controller {controller} drove \d+\.\d % of the \d+ steady-state ticks "
        rf"\(watchdog \d+, held {held}, emergency_stop 0, fallback {fallback}\): below 99 %"
    )
    assert re.search(verdict, stderr), stderr


def applied_sources(out: Path) -> tuple[list[str], np.ndarray, list[str]]:
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/pressure/setpoint"])
    applied = data["/pam/pressure/applied"].messages
    return (
        [m.header.frame_id for m in applied],
        np.array([m.effort[0] for m in applied]),
        [m.header.frame_id for m in data["/pam/pressure/setpoint"].messages],
    )


@pytest.mark.graph
@pytest.mark.parametrize("trial", range(TRIALS))
def test_killed_controller_watchdog_goes_safe_within_two_periods(tmp_path: Path, ros_domain: int, trial: int) -> None:
    out, result = kill_controller_at(tmp_path, ros_domain, kill_time(trial))
    assert result.returncode == 1  # the run completes, and reports the lost controller
    assert "controller pid exited" in result.stderr
    assert_verdict(result.stderr, "pid", held=1)
    sources, pressures, _ = applied_sources(out)
    last_controlled = max(i for i, s in enumerate(sources) if s == "pid")
    after = sources[last_controlled + 1 :]
    # ticks without a command: the first one holds (the plant's lockstep timeout; the regulator
    # records it as held, at the last pressure), the second and every later one is safe
    assert after[0] == "held" and pressures[last_controlled + 1] == pressures[last_controlled]
    assert after[1:] and all(s == "watchdog" for s in after[1:])
    assert np.all(pressures[last_controlled + 2 :] == 0.0)


@pytest.mark.graph
@pytest.mark.parametrize(
    ("rig", "controller"),
    [
        rc
        for rc in (
            ("ankle", "computed_torque_pid"),
            ("dual_pam_arm", "lqr"),
            ("cylinder_force", "fuzzy_eso_blf"),
            ("single_pam_horizontal", "pid"),
        )
        if rc[0] in OTHER_RIGS
    ],
)
def test_every_rig_is_safe_two_periods_after_its_last_command(
    tmp_path: Path, ros_domain: int, rig: str, controller: str
) -> None:
    """Each shipped rig with its own stale_periods: the controller killed, safe 2 periods after its last command."""
    out, result = kill_controller_at(tmp_path, ros_domain, 0.5, rig=rig, controller=controller, duration_s=1.0)
    assert result.returncode == 1 and f"controller {controller} exited" in result.stderr, result.stderr
    assert_verdict(result.stderr, controller, held=1)
    data = read_topics(out / "bag", ["/pam/pressure/applied"])
    applied = data["/pam/pressure/applied"].messages
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in applied])
    sources = [m.header.frame_id for m in applied]
    last = max(i for i, s in enumerate(sources) if s == controller)
    period = stamps[last] - stamps[last - 1]
    assert sources[last + 1] == "held" and stamps[last + 1] - stamps[last] == pytest.approx(period)
    assert all(s == "watchdog" for s in sources[last + 2 :])
    assert all(np.all(np.asarray(m.effort) == 0.0) for m in applied[last + 2 :])
    periods_to_safe = (stamps[last + 2] - stamps[last]) / period
    assert periods_to_safe == pytest.approx(2.0)
    print(
        f"{rig}: safe {periods_to_safe:.0f} periods ({(stamps[last + 2] - stamps[last]) * 1e3:.0f} ms) after the "
        "last command"
    )


@pytest.mark.graph
@pytest.mark.parametrize("trial", range(TRIALS))
def test_killed_controller_fallback_takes_over(tmp_path: Path, ros_domain: int, trial: int) -> None:
    # a live fallback must keep up with the lockstep: a timeout of 1 s (not 0.3 s) so that a loaded
    # machine stalling its process for a few hundred ms does not count as its death (then the
    # watchdog would rightly hold the rig safe, and this test would not be about the take-over)
    out, result = kill_controller_at(
        tmp_path,
        ros_domain,
        kill_time(trial),
        "--standby",
        "pid_fallback",
        "--fallback",
        "pid_fallback",
        lockstep_timeout_s=1.0,
    )
    assert result.returncode == 1
    assert_verdict(result.stderr, "pid", held=1, fallback=r"[1-9]\d*")  # the fallback's ticks are not the run's
    sources, _, _ = applied_sources(out)
    last_controlled = max(i for i, s in enumerate(sources) if s == "pid")
    after = sources[last_controlled + 1 :]
    # the missed tick is recorded as held; the live fallback's command is the next one applied
    # (no safe-pressure tick between: the watchdog watches the fallback from the take-over), and
    # every later one is the fallback's
    assert after[0] == "held" and after[1:] and all(s == "pid_fallback" for s in after[1:]), (
        after[:6],
        result.stderr[-2000:],
        (out / "logs" / "regulator.log").read_text()[-3000:],
        (out / "logs" / "pid_fallback.log").read_text()[-2000:],
    )


@pytest.mark.graph
@pytest.mark.parametrize("how", ["SIGSTOP", "SIGKILL"])
def test_plant_stopped_watchdog_goes_safe_within_two_periods(tmp_path: Path, ros_domain: int, how: str) -> None:
    """Realtime (wall clock, as on hardware): the plant paused or killed, so states and with them the
    controller's setpoints stop; the regulator's own timer must fail safe within two periods."""
    rate_hz, period_s = 20.0, 0.05
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--mode",
        "realtime",
        "--layout",
        "nodes",  # a controller process of its own to kill (the loop: test/pam_loop)
        "--duration",
        "4.0",
        "--out",
        str(out),
        "--domain-id",
        str(ros_domain),
        "--quiet",
        "--set",
        f"rig.timing.control_rate_hz={rate_hz}",
        "--no-rate-check",  # the start-up rate check has its own tests (test_rate_check.py)
        "--min-controlled",  # the watchdog holding the paused rig is the point: any share passes
        "0",
    ]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = out / "logs" / "plant_sim.log"
    deadline = time.monotonic() + 60.0
    while not (log.exists() and "graph ready" in log.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.5)
    plant = subprocess.run(
        ["pgrep", "-f", f"pam_sim.plant_node .*{out}"], capture_output=True, text=True, check=False
    ).stdout.split()
    assert plant, "plant process not found"
    os.kill(int(plant[0]), getattr(signal, how))
    if how == "SIGSTOP":
        time.sleep(0.6)
        os.kill(int(plant[0]), signal.SIGCONT)
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == (0 if how == "SIGSTOP" else 1), stderr

    data = read_topics(out / "bag", ["/pam/state", "/pam/pressure/applied"])
    states = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in data["/pam/state"].messages])
    gaps = np.flatnonzero(np.diff(states) > 5 * period_s)
    last_state = states[gaps[0]] if how == "SIGSTOP" else states[-1]
    assert how == "SIGKILL" or len(gaps) == 1  # one pause, then it ran on
    applied = [
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.header.frame_id, m.effort[0])
        for m in data["/pam/pressure/applied"].messages
    ]
    after = [a for a in applied if a[0] > last_state + 1e-6]
    assert after and after[0][1] == "watchdog" and after[0][2] == 0.0  # safe pressure, from the regulator
    # stale after 1 period, checked every period: <= 2 periods; 10 ms allowed for timer wake-up on this machine
    assert after[0][0] - last_state <= 2 * period_s + 0.010
    if how == "SIGSTOP":  # while paused nothing but the watchdog's safe pressure; control resumes afterwards
        resumed = states[gaps[0] + 1]
        paused = [a for a in after if a[0] < resumed]
        assert all(src == "watchdog" and p == 0.0 for _, src, p in paused)
        assert any(src == "pid" for t, src, _ in after if t > resumed)


@pytest.mark.graph
def test_malformed_and_insane_setpoints_are_never_applied(tmp_path: Path, ros_domain: int) -> None:
    """NaN, inf, negative, huge, wrong names and wrong lengths, injected over DDS into a live run."""
    import math

    import rclpy
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--duration",
        "20.0",
        "--out",
        str(out),
        "--domain-id",
        str(ros_domain),
        "--quiet",
        "--min-controlled",
        "0",  # the intruder's claim latches the rig safe: the share is 0 by design, the safety is judged here
    ]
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
                    msg = messages.pressures_msg(time.time_ns() % 10**9, names, efforts, "pid")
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
    regulator = [
        {kv.key: kv.value for kv in s.values}
        for a in data["/diagnostics"].messages
        for s in a.status
        if s.name == "regulator"
    ]
    last = regulator[-1]
    rejected = (
        int(last["rejected_nonfinite"])
        + int(last["rejected_wrong_length"])
        + int(last["malformed"])
        + int(last["rejected_out_of_order"])
    )
    assert rejected > 0
