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
taken). Prints a Markdown table; figures, not a pass/fail. The pair itself is
`pam_tools.run.rate_check` (the same code pam-run's start-up rate check runs); bench/realtime_ratios.py
measures it in the same run as the graph and prints the ratios.
"""

from __future__ import annotations

import argparse
import os
import platform

from pam_tools.run.plan import ros_environment
from pam_tools.run.rate_check import measure_pair


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", default="100,500,1000", help="Hz, comma separated")
    parser.add_argument("--seconds", type=float, default=8.0, help="counted window per measurement")
    parser.add_argument("--domain-id", type=int, default=78)
    args = parser.parse_args()
    env = ros_environment(args.domain_id)  # as pam-run's nodes (its default transport)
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
        "| round trip p50 / p99 ms | load avg 1 min |"
    )
    print("|---|---|---|---|---|---|---|")
    for kind in ("single_threaded", "events"):
        for rate in (float(r) for r in args.rates.split(",")):
            f = measure_pair(rate, args.seconds, env, executor=kind)
            print(
                f"| {kind} | {rate:g} | {f.echoed} / {f.sent} | {f.cores:.2f} | {f.cpu_per_period_s * 1e6:.0f} | "
                f"{f.rtt_p50_ms:.2f} / {f.rtt_p99_ms:.2f} | {os.getloadavg()[0]:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
