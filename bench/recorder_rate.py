"""Recorder: highest sustained message rate with zero drops, and bytes per message.

    .venv/bin/python bench/recorder_rate.py [--seconds 3]

A publisher in this process sends JointState (one channel, stamped) on /pam/state at a
target rate for a few seconds to a real `recorder` process, once the recorder said ready; the recorder is stopped with
SIGINT and the bag's count is compared with what was sent. With zstd and without
compression. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
READY_TIMEOUT_S = 120.0  # the recorder's start-up on a loaded 2-core machine


def trial(rate: float, seconds: float, compression: str, domain: int) -> tuple[int, int, int]:
    """(sent, recorded, bytes of the .mcap)."""
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from pam_interfaces import messages
    from pam_ros.qos import LATCHED_QOS, LATCHED_READER_QOS, STREAM_QOS
    from pam_tools.bags.bag import iter_counts

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        recorder = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "pam_tools.bags.recorder_node",
                "--ros-args",
                "--params-file",
                str(ROOT / "config" / "single_pam.yaml"),
                "-p",
                f"bag.directory:={bag}",
                "-p",
                "graph.roles:=[recorder, plant]",
                "-p",
                f"bag.compression:={compression}",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        rclpy.init()
        # named as the plant: the recorder keeps /pam/state from the plant role's node only (a stray's
        # messages go under /pam/foreign/*), and the plant role's graph_ready opens its barrier
        node = rclpy.create_node("plant_sim", namespace="/pam")
        pub = node.create_publisher(JointState, "/pam/state", STREAM_QOS)
        # the plant's other topics, so the recorder's start-up barrier completes
        others = [
            node.create_publisher(Clock, "/clock", STREAM_QOS),
            node.create_publisher(JointState, "/pam/pressure/measured", STREAM_QOS),
        ]
        ready: list[str] = []
        node.create_subscription(String, "/pam/graph_ready", lambda m: ready.append(m.data), LATCHED_READER_QOS)
        node.create_publisher(String, "/pam/graph_ready", LATCHED_QOS).publish(String(data="plant"))
        deadline = time.monotonic() + READY_TIMEOUT_S
        while "recorder" not in ready and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if "recorder" not in ready:
            recorder.kill()
            sys.exit(f"recorder_rate: the recorder was not ready after {READY_TIMEOUT_S:g} s")
        del others
        msg = messages.state_msg(0, ["x"], np.zeros(1), np.zeros(1), np.zeros(1))
        sent = 0
        start = time.perf_counter()
        interval = 1.0 / rate
        while (now := time.perf_counter()) - start < seconds:
            due = int((now - start) / interval) + 1
            while sent < due:
                msg.header.stamp = messages.time_msg(time.time_ns())
                pub.publish(msg)
                sent += 1
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        node.destroy_node()
        rclpy.shutdown()
        recorder.send_signal(signal.SIGINT)
        recorder.wait(30)
        recorded = dict(iter_counts(bag))["/pam/state"]
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        return sent, recorded, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--domain-id", type=int, default=78)
    args = parser.parse_args()
    print("| compression | target (msg/s) | sent | recorded | drops | achieved (msg/s) | bytes/msg |")
    print("|---|---|---|---|---|---|---|")
    trials = [(c, r) for c in ("zstd", "none") for r in (2000.0, 5000.0, 10000.0, 20000.0)]
    for i, (compression, rate) in enumerate(trials):  # a fresh domain per trial: no late packets
        sent, recorded, size = trial(rate, args.seconds, compression, args.domain_id + i)
        print(
            f"| {compression} | {rate:.0f} | {sent} | {recorded} | {sent - recorded} | "
            f"{sent / args.seconds:.0f} | {size / max(recorded, 1):.1f} |"
        )


if __name__ == "__main__":
    main()
