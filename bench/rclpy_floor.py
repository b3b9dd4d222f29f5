"""The floor under every realtime figure: what bare rclpy costs on this machine, per period.

    .venv/bin/python bench/rclpy_floor.py [--rates 100,500,1000] [--seconds 8] [--domain-id 78]

Two processes, nothing of pam-rigs in them: a pacer publishes a sensor_msgs/JointState on a
timer at the rate, an echo node sends each one straight back, the pacer takes the echo. This is
the least a two-node control loop can do through rclpy and Fast DDS (two deliveries a period),
so a graph figure divided by this one is a ratio that carries over between machines, where the
absolute figure does not (an Intel box ran the same loop 2-3x slower than the AMD one).

Per executor (rclpy's SingleThreadedExecutor with spin_once, and the C++
`rclpy.experimental.EventsExecutor`) and rate: the cores both processes took (CPU s per wall s),
CPU per period, echoes received of those sent, and the round trip p50 / p99 (publish to echo
taken). Prints a Markdown table; figures, not a pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

ECHO_READY_S = 3.0  # discovery allowance before the pacer starts counting


def _executor(kind: str):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    return EventsExecutor() if kind == "events" else SingleThreadedExecutor()


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def run_echo(kind: str, seconds: float) -> dict[str, float]:
    """Send every JointState on `floor/out` back on `floor/back`; this process's CPU from the
    first echo to the last (the pacer's counted window, as near as one process can tell)."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("floor_echo")
    back = node.create_publisher(JointState, "floor/back", _qos())
    marks: list[float] = []

    def echo(msg: JointState) -> None:
        back.publish(msg)
        if not marks:
            marks.append(time.process_time())
        marks[1:] = [time.process_time()]

    node.create_subscription(JointState, "floor/out", echo, _qos())
    executor = _executor(kind)
    executor.add_node(node)
    end = time.monotonic() + ECHO_READY_S + seconds + 5.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    executor.shutdown()
    rclpy.shutdown()
    return {"cpu_s": marks[-1] - marks[0] if len(marks) == 2 else float("nan")}


def run_pacer(kind: str, rate_hz: float, seconds: float) -> dict[str, float]:
    """Publish at `rate_hz` for `seconds`, take the echoes; the figures of this process."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("floor_pacer")
    out = node.create_publisher(JointState, "floor/out", _qos())
    sent: dict[int, float] = {}
    round_trips: list[float] = []

    def on_echo(msg: JointState) -> None:
        start = sent.pop(msg.header.stamp.nanosec, None)
        if start is not None:
            round_trips.append(time.perf_counter() - start)

    node.create_subscription(JointState, "floor/back", on_echo, _qos())
    msg = JointState(name=["a", "b"], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    count = [0]

    def tick() -> None:
        count[0] += 1
        msg.header.stamp.nanosec = count[0] % 1_000_000_000
        sent[msg.header.stamp.nanosec] = time.perf_counter()
        out.publish(msg)

    executor = _executor(kind)
    executor.add_node(node)
    settle = time.monotonic() + ECHO_READY_S
    while time.monotonic() < settle or out.get_subscription_count() == 0:
        executor.spin_once(timeout_sec=0.05)
    timer = node.create_timer(1.0 / rate_hz, tick)
    cpu0, wall0 = time.process_time(), time.monotonic()
    while time.monotonic() - wall0 < seconds:
        executor.spin_once(timeout_sec=0.05)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    timer.cancel()  # the echoes still in flight are taken below, none sent after the window
    drain = time.monotonic() + 0.5
    while time.monotonic() < drain:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    rclpy.shutdown()
    round_trips.sort()
    pick = (
        (lambda q: round_trips[min(len(round_trips) - 1, int(q * len(round_trips)))] * 1e3)
        if round_trips
        else (lambda q: float("nan"))
    )
    return {
        "sent": count[0],
        "echoed": len(round_trips),
        "cpu_s": cpu,
        "wall_s": wall,
        "rtt_p50_ms": pick(0.5),
        "rtt_p99_ms": pick(0.99),
    }


def measure(kind: str, rate_hz: float, seconds: float, domain: int) -> dict[str, float]:
    """One pacer + echo pair in two fresh processes; CPU of both over the counted window."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    me = [sys.executable, os.path.abspath(__file__)]
    echo = subprocess.Popen(
        [*me, "--role", "echo", "--executor", kind, "--seconds", str(seconds)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    pacer = subprocess.run(
        [*me, "--role", "pacer", "--executor", kind, "--rate", str(rate_hz), "--seconds", str(seconds)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    echo_out, _ = echo.communicate(timeout=ECHO_READY_S + seconds + 30)
    figures = json.loads(pacer.stdout.strip().splitlines()[-1])
    figures["cpu_both_s"] = figures["cpu_s"] + json.loads(echo_out.strip().splitlines()[-1])["cpu_s"]
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--role", choices=("bench", "pacer", "echo"), default="bench")
    parser.add_argument("--executor", choices=("single_threaded", "events"), default="events")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--rates", default="100,500,1000", help="Hz, comma separated")
    parser.add_argument("--seconds", type=float, default=8.0, help="counted window per measurement")
    parser.add_argument("--domain-id", type=int, default=78)
    args = parser.parse_args()
    if args.role == "echo":
        print(json.dumps(run_echo(args.executor, args.seconds)))
        return
    if args.role == "pacer":
        print(json.dumps(run_pacer(args.executor, args.rate, args.seconds)))
        return
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(
        f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"{args.seconds:g} s counted per row\n"
    )
    print(
        "| executor | rate Hz | echoed / sent | cores (both processes) | CPU per period (us) "
        "| round trip p50 / p99 ms |"
    )
    print("|---|---|---|---|---|---|")
    for kind in ("single_threaded", "events"):
        for rate in (float(r) for r in args.rates.split(",")):
            f = measure(kind, rate, args.seconds, args.domain_id)
            per_period_us = f["cpu_both_s"] / max(f["sent"], 1) * 1e6
            print(
                f"| {kind} | {rate:g} | {f['echoed']} / {f['sent']} | {f['cpu_both_s'] / f['wall_s']:.2f} | "
                f"{per_period_us:.0f} | {f['rtt_p50_ms']:.2f} / {f['rtt_p99_ms']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
