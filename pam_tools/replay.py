"""Replay: a bag back into a live graph, or a recorded run through another controller offline.

    pam-replay play <bag> [--rate 2.0 | --step] [--topics /pam/state,...] [--remap /pam/state:=/other/state]
    pam-replay openloop <bag> <rig.yaml> --controller <block> [--out cmp.csv]

`play` publishes the recorded (serialized) messages at their log-time spacing scaled by
`--rate`, or, with `--step`, as fast as the graph acknowledges them with /clock taken from
the bag. `openloop` feeds the run's measured states, pressures and references to a
controller law in-process (no DDS) and compares the commands it would have sent with the
recorded setpoints (RMSE, max difference), e.g. CFTOC's commands on a PI run.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from pam_interfaces.signals import Measurement, Reference


def openloop(bag: Path, rig_file: Path, controller: str, out: Path | None) -> dict[str, float]:
    from pam_control.laws import build_law
    from pam_interfaces.rig import read_rig_file, rig_section
    from pam_tools.bag import read_topics

    params = read_rig_file(rig_file)
    rig = rig_section(params)
    law = build_law(rig, params, controller)
    ns = rig.namespace
    data = read_topics(bag, [f"{ns}/state", f"{ns}/pressure/measured", f"{ns}/reference", f"{ns}/pressure/setpoint"])
    from pam_tools.runs import Aligned

    pressures, references, setpoints = (Aligned(data[f"{ns}/{t}"].messages) for t in
                                        ("pressure/measured", "reference", "pressure/setpoint"))
    rows = []
    from pam_interfaces import messages

    for k, state in enumerate(data[f"{ns}/state"].messages):
        stamp = messages.stamp_ns(state.header.stamp)
        pressure, reference, recorded = pressures.at(stamp), references.at(stamp), setpoints.at(stamp)
        if pressure is None or reference is None or recorded is None:
            continue
        measurement = Measurement(np.asarray(state.position), np.asarray(state.velocity), np.asarray(state.effort),
                                  np.asarray(pressure.effort))
        point = reference.points[0]
        if k == 0 or not rows:
            law.reset(measurement, np.asarray(recorded.effort))
        command = law.compute(stamp / 1e9, measurement, Reference(np.asarray(point.positions),
                                                                 np.asarray(point.velocities),
                                                                 np.asarray(point.accelerations)))
        rows.append((stamp / 1e9, float(recorded.effort[0]), float(command[0])))
    table = np.array(rows)
    diff = table[:, 2] - table[:, 1]
    if out is not None:
        with out.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["t_s", "recorded_setpoint_pa", f"{controller}_command_pa"])
            writer.writerows(rows)
    return {"ticks": float(len(rows)), "rmse_pa": float(np.sqrt(np.mean(diff**2))),
            "max_abs_pa": float(np.abs(diff).max())}


def play(bag: Path, rate: float, step: bool, topics: list[str], remaps: dict[str, str]) -> int:
    """Publish the bag's messages (raw CDR) into the live graph; returns how many were sent."""
    import importlib

    import rclpy
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from pam_interfaces.ros_support import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("pam_replay")
    sent = 0
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
            connections = [c for c in reader.connections if not topics or c.topic in topics]
            publishers = {}
            for c in connections:
                package, _, name = c.msgtype.split("/")
                msg_class = getattr(importlib.import_module(f"{package}.msg"), name)
                publishers[c.topic] = node.create_publisher(msg_class, remaps.get(c.topic, c.topic), STREAM_QOS)
            deadline = time.monotonic() + 10.0  # wait for someone to listen (reliable, volatile QoS)
            while time.monotonic() < deadline and any(p.get_subscription_count() < 1 for p in publishers.values()):
                time.sleep(0.05)
            first_log: int | None = None
            started = time.monotonic()
            for connection, log_time, raw in reader.messages(connections=connections):
                if first_log is None:
                    first_log = log_time
                if not step:
                    due = (log_time - first_log) / 1e9 / rate
                    delay = due - (time.monotonic() - started)
                    if delay > 0:
                        time.sleep(delay)
                publishers[connection.topic].publish(bytes(raw))
                sent += 1
                if step:
                    publishers[connection.topic].wait_for_all_acked(rclpy.duration.Duration(seconds=1.0))
            for publisher in publishers.values():  # nothing still in flight when we leave
                publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return sent


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="pam-replay", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_play = sub.add_parser("play")
    p_play.add_argument("bag", type=Path)
    p_play.add_argument("--rate", type=float, default=1.0)
    p_play.add_argument("--step", action="store_true", help="as fast as acknowledged, /clock from the bag")
    p_play.add_argument("--topics", default="", help="comma-separated topics (default: all)")
    p_play.add_argument("--remap", action="append", default=[], metavar="FROM:=TO")
    p_open = sub.add_parser("openloop")
    p_open.add_argument("bag", type=Path)
    p_open.add_argument("rig", type=Path)
    p_open.add_argument("--controller", required=True)
    p_open.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.command == "openloop":
        result = openloop(args.bag, args.rig, args.controller, args.out)
        print(f"{args.controller} on {args.bag}: {result['ticks']:.0f} ticks, command vs recorded setpoint: "
              f"RMSE {result['rmse_pa']:.1f} Pa, max {result['max_abs_pa']:.1f} Pa")
        return
    remaps = dict(item.split(":=", 1) for item in args.remap)
    topics = [t for t in args.topics.split(",") if t]
    count = play(args.bag, args.rate, args.step, topics, remaps)
    print(f"published {count} messages", file=sys.stderr)


if __name__ == "__main__":
    main()
