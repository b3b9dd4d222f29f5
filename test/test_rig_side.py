"""The fused rig side (`pam-run --fused`, `pam_sim.rig_side_node`) over DDS, realtime, single PAM at 100 Hz.

Plant and regulator are wired by direct calls; the safety against strays must hold as with separate
processes: the rogue's attacks of `test_attacks.py` (forged stamps, a second sender, bad selects,
set_parameters, e-stop, reset), a killed controller (safe within 2 periods on the regulator's own
timer), a stray publisher on `pressure/applied` (never moves the plant, ends the run safe), bad
setpoints from the controller itself (rejected, counted as with separate nodes; here with
`plant_daq` on its fake backend), and `pressure/applied` still recorded.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_tools.bags.bag import read_topics
from test.test_attacks import (
    NOISE_PA,
    P_MAX,
    PERIOD,
    ROLE,
    STOPS_ACCEPTED,
    Rogue,
    assert_applied_safe,
    assert_parameters_refused,
    assert_service_stop_held_until_released,
    attack,
    regulator_status,
    stamp_s,
    start_run,
)

FUSED = ("--fused", "--keep-going", *STOPS_ACCEPTED)


def kill_controller(out: Path) -> None:
    pattern = f"controller.result_file:={out}"
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True, check=False).stdout.split()
    assert found, "controller process not found"
    subprocess.run(["kill", f"-{signal.SIGKILL.value}", found[0]], check=True)


@pytest.mark.graph
def test_fused_rig_side_holds_attacks_killed_controller_and_stray_applied(tmp_path: Path, ros_domain: int) -> None:
    """One run, in turn: the rogue's attacks, the controller SIGKILLed, a stray publisher on pressure/applied."""
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    out = tmp_path / "run"
    runner = start_run(out, ros_domain, "realtime", 8.0, *FUSED)
    rogue = Rogue(runner, lockstep=False)
    sent = 0
    try:
        rogue.join()
        answers = attack(rogue)
        rogue.wait_run_time(answers["last_attack"] + 0.7)
        kill_controller(out)
        rogue.spin_for(0.5)
        pub = rogue.node.create_publisher(JointState, "/pam/pressure/applied", STREAM_QOS)
        first = time.time()
        while runner.poll() is None and time.time() - first < 20.0:
            pub.publish(messages.pressures_msg(time.time_ns(), ["muscle"], [5e6], "rogue"))
            sent += 1
            rogue.rclpy.spin_once(rogue.node, timeout_sec=0.005)
    except BaseException:
        end_run(runner)
        raise
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 1 and "controller pid exited" in stderr, stderr  # --keep-going: reported
    assert "exited with code 3" in stderr and "pressure/applied has publishers" in stderr, stderr
    assert_parameters_refused(answers["parameters"])
    assert not answers["refused"].success and "still held" in answers["refused"].message
    cleared = answers["cleared"].message  # the first stop's reason, then how many came after it and the last
    assert answers["cleared"].success and cleared.startswith("cleared: emergency stop (")
    assert "emergency stop (emergency_stop topic" in cleared, cleared
    assert answers["stopped"].success and "safe pressure [0.0] Pa applied" in answers["stopped"].message
    assert_service_stop_held_until_released(answers)
    assert answers["cleared_service"].success

    data = read_topics(
        out / "bag", ["/pam/pressure/applied", "/pam/pressure/measured", "/diagnostics", "/pam/active_controller"]
    )
    applied = [m for m in data["/pam/pressure/applied"].messages if m.header.frame_id != "rogue"]
    assert len(applied) > 300  # still recorded: the regulator publishes what it hands to the plant
    assert_applied_safe(applied)
    measured = np.array([m.effort[0] for m in data["/pam/pressure/measured"].messages])
    assert measured.min() >= -NOISE_PA and measured.max() <= P_MAX + NOISE_PA  # the rogue's 5 MPa never arrived
    assert measured.max() <= max(m.effort[0] for m in applied) + NOISE_PA
    assert {m.data for m in data["/pam/active_controller"].messages} == {"pid"}
    t0 = stamp_s(data["/pam/pressure/measured"].messages[0])
    after = [m.header.frame_id for m in applied if stamp_s(m) - t0 > answers["last_attack"] + 0.1]
    assert after.count("pid") >= 10  # the controller drove again after the attacks
    status = regulator_status(data["/diagnostics"].messages)
    assert int(status["rejected_second_sender"]) >= 0.9 * rogue.sent_forged
    assert int(status["refused_select_requests"]) == 4
    assert int(status["refused_parameter_changes"]) == 3
    log = (out / "logs" / "rig_host.log").read_text()
    assert "two publishers claim controller 'pid': /pam/pid and /rogue" in log, log[-2000:]
    # the killed controller: the regulator's own timer applies the safe pressure within 2 periods of the last
    # accepted command. Stamps on one wall clock: the watchdog's is its trip time; a command's is its state's
    # sample time, at most 1 period (the stale limit) before its acceptance; 10 ms for timer wake-up
    last_pid = max(i for i, m in enumerate(applied) if m.header.frame_id == "pid")
    safe = next(i for i in range(last_pid + 1, len(applied)) if applied[i].header.frame_id == "watchdog")
    assert applied[safe].effort[0] == 0.0
    time_to_safe = stamp_s(applied[safe]) - stamp_s(applied[last_pid])
    assert time_to_safe <= 3 * PERIOD + 0.010, time_to_safe
    # the stray publisher: found by the plant's 0.2 s publisher check, the run ends safe
    plant = [s for a in data["/diagnostics"].messages for s in a.status if s.name == "plant_sim"]
    assert any(s.level in (2, b"\x02") and "pressure/applied has publishers" in s.message for s in plant)
    detected = next(line for line in log.splitlines() if "pressure/applied has publishers" in line)
    detected_s = float(detected.split("[")[2].split("]")[0])
    assert detected_s - first < 1.0  # the 0.2 s publisher check (plus discovery)
    print(
        f"fused: controller killed, safe {time_to_safe * 1e3:.1f} ms after the last command's sample; stray applied "
        f"publisher detected {detected_s - first:.3f} s after its first message ({sent} sent); {status}"
    )


def end_run(runner: subprocess.Popen) -> None:
    """A failed test ends its run (SIGTERM: nodes close cleanly), so no node outlives it on the domain."""
    runner.terminate()
    try:
        runner.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        runner.kill()
        runner.communicate()


class Controller:
    """The test as the run's `pid` controller (`--external-controllers`): the contract's endpoints of it."""

    def __init__(self) -> None:
        import rclpy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        from pam_ros.qos import LATCHED_QOS, STREAM_QOS

        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("pid", namespace="/pam")
        self.states = 0
        self.subs = [
            self.node.create_subscription(JointState, "/pam/state", self._on_state, STREAM_QOS),
            self.node.create_subscription(JointState, "/pam/pressure/measured", lambda m: None, STREAM_QOS),
            self.node.create_subscription(JointTrajectory, "/pam/reference", lambda m: None, STREAM_QOS),
            self.node.create_subscription(JointState, "/pam/pressure/applied", lambda m: None, STREAM_QOS),
        ]
        self.setpoint = self.node.create_publisher(JointState, "/pam/pressure/setpoint", STREAM_QOS)
        # one latched writer per role: a writer keeps one value (depth 1), so a barrier that matched after
        # both were published from one writer saw only the last role and waited forever (flaky: 2 of 4 runs)
        self.ready = {
            role: self.node.create_publisher(String, "/pam/graph_ready", LATCHED_QOS) for role in ("controller", ROLE)
        }
        self.announced = False

    def _on_state(self, msg: Any) -> None:
        self.states += 1

    def spin_until(self, runner: subprocess.Popen, done: Any, timeout_s: float = 60.0) -> None:
        from std_msgs.msg import String

        deadline = time.monotonic() + timeout_s
        while not done() and runner.poll() is None and time.monotonic() < deadline:
            matched = all(s.get_publisher_count() >= 1 for s in self.subs)
            if not self.announced and matched and self.setpoint.get_subscription_count() >= 2:  # + recorder
                for role, publisher in self.ready.items():  # start_run waits for a fault injector too
                    publisher.publish(String(data=role))
                self.announced = True
            self.rclpy.spin_once(self.node, timeout_sec=0.002)

    def send(self, values: list[float]) -> None:
        from pam_interfaces import messages

        self.setpoint.publish(messages.pressures_msg(time.time_ns(), ["muscle"], values, "pid"))

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown()


@pytest.mark.graph
def test_fused_bad_setpoints_are_rejected_and_counted(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    # plant_daq with the fake backend in the fused pair (the hardware path), the test as the controller
    fake_daq = ("--plant", "daq", "--set", "daq.backend=fake")
    # the test is the controller and sends a bad setpoint two periods in three: the watchdog's ticks are the point
    runner = start_run(
        out, ros_domain, "realtime", 3.0, "--fused", "--external-controllers", *fake_daq, *STOPS_ACCEPTED
    )
    controller = Controller()
    bad = [math.nan, math.inf, -math.inf]
    sent = {"good": 0, "nonfinite": 0, "clipped": 0}
    try:
        controller.spin_until(runner, lambda: controller.states > 20)
        assert controller.states > 20, "the run never started"
        while runner.poll() is None and controller.states < 250:
            count = controller.states
            i = sum(sent.values())
            if i % 3 == 0:
                controller.send([bad[i // 3 % 3]])
                sent["nonfinite"] += 1
            elif i % 3 == 1:
                controller.send([5e6 if i % 6 == 1 else -1e9])  # out of range: clamped, never applied
                sent["clipped"] += 1
            else:
                controller.send([2e5])
                sent["good"] += 1
            controller.spin_until(runner, lambda c=count: controller.states > c, timeout_s=1.0)  # one per period
    except BaseException:
        end_run(runner)
        raise
    finally:
        controller.close()
    _, stderr = runner.communicate(timeout=60)
    assert runner.returncode == 0, stderr
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/pressure/measured", "/diagnostics"])
    applied = data["/pam/pressure/applied"].messages
    values = np.array([m.effort[0] for m in applied])
    assert np.all(np.isfinite(values)) and values.min() >= 0.0 and values.max() <= P_MAX
    measured = np.array([m.effort[0] for m in data["/pam/pressure/measured"].messages])
    assert measured.max() <= P_MAX + NOISE_PA
    status = regulator_status(data["/diagnostics"].messages)
    assert int(status["rejected_nonfinite"]) == sent["nonfinite"], (status, sent)
    late = int(status["rejected_too_old"]) + int(status["rejected_future"]) + int(status["rejected_out_of_order"])
    assert int(status["clipped"]) >= sent["clipped"] - late, (status, sent)  # a loaded machine delays a few
    assert all(m.header.frame_id in ("pid", "watchdog") for m in applied)
    print(f"fused: sent {sent}; regulator counted {status}")
