"""pam-run's verdict over the real graph: a run its controller drove passes, one an emergency stop
took over exits 1 naming the share, unless `--min-controlled` accepts it."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pam_tools.bags.bag import read_topics

CONFIG = Path(__file__).resolve().parents[1] / "config"
ROLE = "fault_injector"
RATE_HZ, DURATION_S, STOP_AT_S = 100, 2.0, 1.0  # single_pam.yaml's rate


def pam_run(out: Path, domain: int, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--duration",
        str(DURATION_S),
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        *extra,
    ]


def control(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())["control"]


@pytest.mark.graph
def test_a_lockstep_run_its_controller_drove_passes_with_100_percent(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    result = subprocess.run(pam_run(out, ros_domain), capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    states = len(read_topics(out / "bag", ["/pam/state"])["/pam/state"].messages)
    assert states == RATE_HZ * DURATION_S + 1
    got = control(out)
    assert got["controlled_pct"] == 100.0 and got["passed"] is True
    assert got["steady_state_ticks"] == states  # the controller drove from the first tick
    assert got["ticks_by_driver"] == {
        "controlled": states,
        "watchdog": 0,
        "held": 0,
        "emergency_stop": 0,
        "fallback": 0,
        "other": 0,
        "none": 0,
    }
    assert got["startup_delay_s"] == 0.0 and got["startup_clock"] == "sim"
    assert f"controlled 100.00 % of {states} steady-state ticks (pid; watchdog 0" in result.stdout


@pytest.mark.graph
def test_a_realtime_run_gives_its_start_up_on_the_wall_clock(tmp_path: Path, ros_domain: int) -> None:
    """Realtime: the start-up delay from the first state and from the nodes' start, in wall seconds; the share
    by the realtime rule (any share accepted: the rate held on a shared 2-core box is not this test's point)."""
    out = tmp_path / "run"
    realtime = ("--mode", "realtime", "--quiet", "--no-rate-check", "--min-controlled", "0")
    result = subprocess.run(
        pam_run(out, ros_domain, *realtime), capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr
    got = control(out)
    assert got["startup_clock"] == "wall"
    assert 0 < got["first_state_from_launch_wall_s"] <= got["startup_from_launch_wall_s"] < 60
    assert got["startup_delay_s"] == pytest.approx(
        got["startup_from_launch_wall_s"] - got["first_state_from_launch_wall_s"], abs=1e-6
    )
    drivers = got["ticks_by_driver"]
    assert got["steady_state_ticks"] == sum(drivers.values()) and drivers["controlled"] > 0
    assert drivers["held"] == drivers["emergency_stop"] == drivers["fallback"] == drivers["none"] == 0
    print(
        f"realtime 100 Hz: nodes started -> first state {got['first_state_from_launch_wall_s']:.2f} s -> first "
        f"controlled pressure {got['startup_delay_s']:.3f} s later; controlled {got['controlled_pct']:.1f} %"
    )


def run_with_stop(out: Path, domain: int, *extra: str) -> subprocess.CompletedProcess:
    """A lockstep run whose regulator gets `emergency_stop` true at sim time STOP_AT_S (held to the end)."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, String

    from pam_ros.qos import LATCHED_QOS, STREAM_QOS

    cmd = pam_run(out, domain, "--quiet", "--wait-for", ROLE, *extra)
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node("fault_injector")
    stamps: list[float] = []
    node.create_subscription(
        JointState,
        "/pam/state",
        lambda m: stamps.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    estop = node.create_publisher(Bool, "/pam/emergency_stop", STREAM_QOS)
    ready = node.create_publisher(String, "/pam/graph_ready", LATCHED_QOS)
    announced = stopped = False
    deadline = time.monotonic() + 90.0
    try:
        while runner.poll() is None and time.monotonic() < deadline:
            if not announced and estop.get_subscription_count() >= 2:  # regulator and recorder
                ready.publish(String(data=ROLE))
                announced = True
            if not stopped and stamps and stamps[-1] - stamps[0] >= STOP_AT_S:
                estop.publish(Bool(data=True))
                stopped = True
            rclpy.spin_once(node, timeout_sec=0.005)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    stdout, stderr = runner.communicate(timeout=60)
    assert stopped, f"the run ended before the stop: {stderr[-2000:]}"
    return subprocess.CompletedProcess(cmd, runner.returncode, stdout, stderr)


@pytest.mark.graph
def test_an_emergency_stop_mid_run_exits_1_naming_the_share_unless_accepted(tmp_path: Path, ros_domain: int) -> None:
    ticks = int(RATE_HZ * DURATION_S) + 1
    result = run_with_stop(tmp_path / "stopped", ros_domain)
    assert result.returncode == 1, result.stderr
    got = control(tmp_path / "stopped")
    drivers = got["ticks_by_driver"]
    # the stop comes after about STOP_AT_S of the run (the injector sees a state, the regulator then stops
    # on its next tick or the one after); every tick from it on is the emergency stop's
    assert got["steady_state_ticks"] == ticks == drivers["controlled"] + drivers["emergency_stop"]
    assert RATE_HZ * STOP_AT_S <= drivers["controlled"] <= RATE_HZ * STOP_AT_S + 10
    assert drivers["watchdog"] == drivers["held"] == drivers["fallback"] == 0
    assert got["controlled_pct"] == pytest.approx(100 * drivers["controlled"] / ticks) and got["passed"] is False
    lines = [line for line in result.stderr.splitlines() if "steady-state ticks" in line]
    assert lines == [
        f"pam-run: the controller pid drove {100 * drivers['controlled'] / ticks:.1f} % of the {ticks} steady-state "
        f"ticks (watchdog 0, held 0, emergency_stop {drivers['emergency_stop']}, fallback 0): below 99 %"
    ], result.stderr
    print(lines[0])

    accepted = run_with_stop(tmp_path / "accepted", ros_domain, "--min-controlled", "0")
    assert accepted.returncode == 0, accepted.stderr
    got = control(tmp_path / "accepted")
    assert got["passed"] is True and got["min_controlled_pct"] == 0.0
    assert got["ticks_by_driver"]["emergency_stop"] >= ticks - RATE_HZ * STOP_AT_S - 10
    assert not re.search("steady-state ticks", accepted.stderr)


@pytest.mark.parametrize("value", ["101", "-5", "nan", "all"])
def test_a_bad_min_controlled_is_one_line_exit_2(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.run.cli import parse_args

    with pytest.raises(SystemExit) as stopped:
        parse_args([str(CONFIG / "single_pam.yaml"), "--min-controlled", value])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pam-run: error: argument --min-controlled:"), err
