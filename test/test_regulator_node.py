"""The regulator node alone over DDS, as `ros2 run` starts it: the rig's default controller is active,
the latched `active_controller` holds one value (the current one), refused requests change nothing."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[1] / "config"


def latched_values(node, topic: str, wait_s: float = 1.5) -> list[str]:
    """What a late subscriber to a latched topic receives."""
    import rclpy
    from std_msgs.msg import String

    from pam_ros.qos import LATCHED_READER_QOS

    got: list[str] = []
    sub = node.create_subscription(String, topic, lambda m: got.append(m.data), LATCHED_READER_QOS)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)
    node.destroy_subscription(sub)
    return got


@pytest.mark.graph
def test_ros2_run_regulator_shows_the_rig_default_and_one_latched_value(ros_domain: int) -> None:
    import rclpy
    from std_msgs.msg import String

    from pam_ros.qos import STREAM_QOS

    regulator = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_control.regulator_node",
            "--ros-args",
            "-r",
            "__ns:=/pam",
            "--params-file",
            str(CONFIG / "ankle.yaml"),
            "-p",
            "rig.timing.mode:=realtime",
            "-p",
            "selector.standby:=[pid]",
            "-p",
            "graph.roles:=[regulator]",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("operator")
    try:
        select = node.create_publisher(String, "/pam/select_controller", STREAM_QOS)
        deadline = time.monotonic() + 30.0
        while select.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert select.get_subscription_count() >= 1, "the regulator never subscribed"
        # rig.defaults.controller, not ''
        assert latched_values(node, "/pam/active_controller") == ["computed_torque_pid"]
        for request in ("ghost", "pid@nan", "x" * 100_000, "pid", "computed_torque_pid", "pid"):
            select.publish(String(data=request))
            time.sleep(0.1)  # each valid one takes effect on the regulator's next period (50 Hz)
        assert latched_values(node, "/pam/active_controller") == ["pid"]  # one value, the current one
    finally:
        node.destroy_node()
        rclpy.shutdown()
        regulator.terminate()
        _, stderr = regulator.communicate(timeout=30)
    assert stderr.count("ignored select_controller") == 1  # three refused, logged once a second
    assert "not a controller of this run" in stderr
