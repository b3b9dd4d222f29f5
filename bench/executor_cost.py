"""CPU per message received: rclpy's SingleThreadedExecutor, the data loop of run_node, EventsExecutor.

    .venv/bin/python bench/executor_cost.py [--messages 4000]

A publisher process sends JointState at about 1 kHz to a subscriber process built like a
pam-rigs node (parameter services, a diagnostics timer, QoS event handlers). The
subscriber's CPU time (user + sys, all threads) per message received is printed for
`executor: single_threaded`, the split spinner (`pam_ros.data_loop`) and `events`
(`rclpy.experimental.EventsExecutor`, C++), each spun as `pam_ros.runner` spins it; the kinds
are interleaved run by run (same minute). Median of the repeats; figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import threading
import time

import numpy as np

TOPIC = "/bench/state"
KINDS = ("single_threaded", "split", "events")


def subscriber(kind: str, count: int) -> None:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from pam_ros.endpoints import data_subscription, wall_timer
    from pam_ros.runner import start_spinning

    rclpy.init()
    node = Node("bench_subscriber")
    received = [0]
    done = threading.Event()

    def on_state(_msg: JointState) -> None:
        received[0] += 1
        if received[0] == 1:
            marks.append(resource.getrusage(resource.RUSAGE_SELF))
        if received[0] == count + 1:
            marks.append(resource.getrusage(resource.RUSAGE_SELF))
            done.set()

    marks: list[resource.struct_rusage] = []
    data_subscription(node, JointState, TOPIC, on_state)
    wall_timer(node, 1.0, lambda: None)  # a node always has some timer (diagnostics, barrier)
    stop = threading.Event()
    executor, threads = start_spinning(kind, [node], stop, poll_s=0.1)  # as pam_ros.runner spins it
    done.wait(120)
    stop.set()
    executor.wake()
    for thread in threads:
        thread.join(timeout=2.0)
    executor.shutdown(timeout_sec=2.0)
    a, b = marks
    cpu = (b.ru_utime - a.ru_utime) + (b.ru_stime - a.ru_stime)
    print(f"{cpu / count * 1e6:.1f}")
    node.destroy_node()
    rclpy.shutdown()


def publisher(count: int) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(JointState, TOPIC, STREAM_QOS)
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(0.5)
    for i in range(count + 50):
        pub.publish(messages.state_msg(i, ["x"], np.array([0.05]), np.array([0.0]), np.array([1.0])))
        time.sleep(0.001)
    node.destroy_node()
    rclpy.shutdown()


def measure(kind: str, count: int, domain: int) -> float:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    sub = subprocess.Popen(
        [sys.executable, __file__, "--role", "sub", "--kind", kind, "--messages", str(count)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    pub = subprocess.Popen([sys.executable, __file__, "--role", "pub", "--messages", str(count)], env=env)
    out, _ = sub.communicate(timeout=180)
    pub.wait(60)
    return float(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--role", choices=("bench", "sub", "pub"), default="bench")
    parser.add_argument("--kind", choices=KINDS, default="split")
    parser.add_argument("--domain-id", type=int, default=78)
    args = parser.parse_args()
    if args.role == "sub":
        subscriber(args.kind, args.messages)
        return
    if args.role == "pub":
        publisher(args.messages)
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, Fast DDS")
    print("| spinner | CPU per message received (us, median of runs) | runs |")
    print("|---|---|---|")
    runs: dict[str, list[float]] = {kind: [] for kind in KINDS}
    for _ in range(args.repeats):  # interleaved: each repeat runs every kind once
        for kind in KINDS:
            runs[kind].append(measure(kind, args.messages, args.domain_id))
    results = {kind: float(np.median(values)) for kind, values in runs.items()}
    for kind in KINDS:
        print(f"| {kind} | {results[kind]:.0f} | {', '.join(f'{r:.0f}' for r in runs[kind])} |")
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f}")
    print(f"ratio single_threaded / split: {results['single_threaded'] / results['split']:.2f}")
    print(f"ratio events / split: {results['events'] / results['split']:.2f}")


if __name__ == "__main__":
    main()
