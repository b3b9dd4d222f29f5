"""A stray node floods a data topic: memory and timer ticks of the victim, per executor.

    .venv/bin/python bench/stray_flood.py [--rate-hz 10000] [--seconds 20] [--callback-ms 0.5] [--repeats 2]

The victim is a node in this process spun as `pam_ros.runner` spins it (`split`: data loop +
SingleThreadedExecutor; `events`: rclpy's EventsExecutor), with a data subscription whose callback
costs `--callback-ms` of CPU and a 10 ms timer. A second process publishes JointState on that
topic at `--rate-hz` (STREAM_QOS, as the graph's) for `--seconds`. Printed per run: messages sent
and served, the timer's ticks against those due, the victim's RSS every 5 s. Executors are
interleaved run by run (same minute); figures, not pass/fail. Set ROS_DOMAIN_ID to your own.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

TOPIC = "/bench/flood"
KINDS = ("split", "events")

FLOODER = """
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from pam_ros.qos import STREAM_QOS
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
rclpy.init()
pub = rclpy.create_node("stray").create_publisher(JointState, sys.argv[3], STREAM_QOS)
msg = JointState(name=["pam"], position=[0.0])
sent, failed, t0 = 0, 0, time.monotonic()
while time.monotonic() - t0 < seconds:
    try:
        pub.publish(msg)
        sent += 1
    except Exception:  # Fast DDS refuses a write now and then under this load
        failed += 1
    lag = t0 + (sent + failed) / rate - time.monotonic()
    if lag > 0:
        time.sleep(lag)
print(sent)
"""


def rss_mb() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def one_run(kind: str, rate_hz: float, seconds: float, callback_ms: float) -> str:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from pam_ros.endpoints import data_subscription
    from pam_ros.runner import start_spinning

    context = Context()
    rclpy.init(context=context)
    node = Node("victim", context=context)
    served = [0]

    def on_state(_msg: JointState) -> None:
        served[0] += 1
        until = time.perf_counter() + callback_ms * 1e-3
        while time.perf_counter() < until:
            pass

    ticks: list[float] = []
    data_subscription(node, JointState, TOPIC, on_state)
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    stop = threading.Event()
    executor, threads = start_spinning(kind, [node], stop, context=context, poll_s=0.1)
    time.sleep(0.5)
    rss = [rss_mb()]
    started = time.monotonic()
    flooder = subprocess.Popen(
        [sys.executable, "-c", FLOODER, str(rate_hz), str(seconds), TOPIC], stdout=subprocess.PIPE, text=True
    )
    while flooder.poll() is None:
        time.sleep(0.25)
        if time.monotonic() - started >= 5.0 * len(rss):
            rss.append(rss_mb())
    ended = time.monotonic()
    sent = int((flooder.stdout.read() if flooder.stdout else "").strip() or 0)
    due = int((ended - started) / 0.01)
    ran = sum(1 for t in ticks if started <= t <= ended)
    rss.append(rss_mb())
    stop.set()
    executor.wake()
    for thread in threads:
        thread.join(timeout=2.0)
    executor.shutdown(timeout_sec=2.0)
    node.destroy_node()
    context.try_shutdown()
    trace = " ".join(f"{r:.0f}" for r in rss)
    return f"| {kind} | {sent} | {served[0]} | {ran} of {due} | {trace} | {rss[-1] - rss[0]:+.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate-hz", type=float, default=10_000.0)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--callback-ms", type=float, default=0.5)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(
        f"stray flood {args.rate_hz:g} Hz for {args.seconds:g} s, callback {args.callback_ms:g} ms; "
        f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    print("| executor | sent | served | 10 ms timer ticks | RSS MB (start, every 5 s, end) | RSS growth MB |")
    print("|---|---|---|---|---|---|")
    for _ in range(args.repeats):
        for kind in KINDS:
            print(one_run(kind, args.rate_hz, args.seconds, args.callback_ms), flush=True)
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
