"""Replay: a bag back into a live graph, or a recorded run through another controller offline.

    pam-replay play <bag> [--rate 2.0 | --step] [--topics /pam/state,...] [--remap /pam/state:=/other/state]
    pam-replay openloop <bag> <rig.yaml> --controller <block> [--out cmp.csv]

`play` publishes the recorded (serialized) messages at their log-time spacing scaled by
`--rate`, or, with `--step`, as fast as the graph acknowledges them with /clock taken from
the bag. `openloop` feeds the run's measured states, pressures and references to a
controller law in-process (no DDS) and compares the commands it would have sent with the
recorded setpoints (RMSE, max difference), e.g. CFTOC's commands on a PI run.

Command topics (pressure/setpoint, pressure/applied, emergency_stop, select_controller, in
any namespace) drive a rig's pressures, so `play` never publishes them by default: each must
be named in `--topics` AND remapped (`--remap`) out of the namespace it was recorded in
(e.g. `/pam/pressure/setpoint:=/replay/pressure/setpoint`); otherwise one refusal line,
exit 2, nothing published. The regulator's reset is a service and is never in a bag.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import topics as contract
from pam_interfaces.signals import Measurement, Reference
from pam_tools.bags.tools import BagError, verify_bag
from pam_tools.cli import OneLineParser, positive_number

# Topics whose messages move a rig's pressure or its control: never replayed into the
# namespace they were recorded in (a replay must not drive a live rig).
COMMAND_TOPICS = (contract.SETPOINT, contract.APPLIED, contract.EMERGENCY_STOP, contract.SELECT_CONTROLLER)
TOPIC_NAME = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")  # used with fullmatch: `$` accepts a final "\n"


class ReplayError(Exception):
    """Bad replay input: one line naming it, exit 2, nothing published."""


def command_namespace(topic: str) -> str | None:
    """The namespace a command topic was recorded in (`/pam` for /pam/pressure/applied), else None."""
    for command in COMMAND_TOPICS:
        if topic.endswith("/" + command):
            return topic[: -len(command) - 1] or "/"
    return None


def plan(recorded: list[str], wanted: list[str], remaps: dict[str, str]) -> tuple[list[str], list[str]]:
    """(topics to publish, command topics left out); ReplayError on any bad name or unsafe request."""
    for name in wanted:
        if name not in recorded:
            raise ReplayError(f"--topics {name}: not in the bag (it has {', '.join(recorded)})")
    for source, target in remaps.items():
        if source not in recorded:
            raise ReplayError(f"--remap {source}:={target}: {source} is not in the bag")
        if not TOPIC_NAME.fullmatch(target):
            raise ReplayError(f"--remap {source}:={target}: {target!r} is not an absolute ROS topic name")
        if command_namespace(target) is not None and command_namespace(source) is None:
            # e.g. /pam/pressure/measured:=/pam/pressure/applied: same message type, so the plant
            # would take recorded pressures as the regulator's output (around every limit)
            raise ReplayError(
                f"--remap {source}:={target}: {target} is a command topic name; only a recorded "
                "command topic, named in --topics, may be replayed onto one"
            )
    chosen = wanted or recorded
    skipped = [t for t in chosen if command_namespace(t) is not None and t not in wanted]
    for topic in wanted:
        namespace = command_namespace(topic)
        if namespace is None:
            continue
        target = remaps.get(topic, topic)
        inside = namespace.rstrip("/") + "/"
        if target == topic or target.startswith(inside):
            raise ReplayError(
                f"{topic} is a command topic: replayed into {namespace} it would drive a live rig; "
                f"remap it out of {namespace} (e.g. --remap {topic}:=/replay{topic})"
            )
    return [t for t in chosen if t not in skipped], skipped


# Nodes that act on command topics: a replayed command must not reach one, whatever its namespace.
RIG_NODES = ("regulator", "plant_sim", "plant_daq", "rig_host")


def refuse_live_rig_subscribers(
    node: Any, targets: list[str], timeout_s: float = 3.0, matched: Mapping[str, int] | None = None
) -> None:
    """ReplayError if a live regulator or plant subscribes to a (remapped) command topic.

    A subscriber's node name arrives after its endpoint (ROS discovery info), and the endpoint can
    reach the graph after our publisher matched it (`matched`: the publisher's subscription count
    per target): an endpoint not yet listed, or whose node stays unknown, for `timeout_s` is
    refused too (fail closed).
    """
    deadline = time.monotonic() + timeout_s
    for target in targets:
        while True:
            infos = node.get_subscriptions_info_by_topic(target)
            unknown = [i for i in infos if i.node_name in ("", contract.UNKNOWN_NODE)]
            unlisted = (matched or {}).get(target, 0) > len(infos)
            if not (unknown or unlisted) or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        if unknown or unlisted:
            raise ReplayError(f"{target}: cannot tell which node subscribes to it; not replaying a command there")
        for info in infos:
            if info.node_name in RIG_NODES:
                raise ReplayError(
                    f"{target}: a live {info.node_name} ({info.node_namespace}) subscribes to it; "
                    "a replayed command must not reach a rig"
                )
        namespace = command_namespace(target)
        # node names can be remapped (-r __node:=left_regulator): a plant publishing state in the
        # target's namespace is a live rig whatever its nodes are called
        state = contract.resolve(namespace or "/", contract.STATE)
        if namespace is not None and infos and node.get_publishers_info_by_topic(state):
            raise ReplayError(f"{target}: a live rig publishes {state}; a replayed command must not reach a rig")


def refuse_live_publishers(node: Any, targets: list[str]) -> None:
    """ReplayError if anything but this node publishes on a target topic.

    A topic a live graph publishes (a plant's `state` and `/clock`, a reference, a controller's
    setpoints) would get recorded and live messages mixed: a live controller would act on a
    recorded state, a live regulator's lockstep clock would jump with a recorded stamp, and every
    use_sim_time node's time with a recorded `/clock`. Replay goes into an empty graph, or a
    namespace of its own (--remap).
    """
    own = (node.get_name(), node.get_namespace())
    for target in targets:
        live = [i for i in node.get_publishers_info_by_topic(target) if (i.node_name, i.node_namespace) != own]
        if live:
            who = live[0].node_name if live[0].node_name not in ("", contract.UNKNOWN_NODE) else "a node"
            raise ReplayError(
                f"{target}: {who} publishes it live; replayed messages would mix with the live "
                f"graph's (remap the bag out of it, e.g. --remap {target}:=/replay{target})"
            )


def parse_remaps(items: list[str]) -> dict[str, str]:
    """`FROM:=TO` items -> mapping; ReplayError naming a malformed one."""
    remaps = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not TOPIC_NAME.fullmatch(source) or not target:
            raise ReplayError(
                f"--remap {item!r}: expected FROM:=TO with absolute topic names, e.g. /pam/state:=/other/state"
            )
        remaps[source] = target
    return remaps


def openloop(bag: Path, rig_file: Path, controller: str, out: Path | None) -> dict[str, float]:
    from pam_control.laws import build_law
    from pam_interfaces.rig import read_rig_file, rig_section
    from pam_tools.bags.bag import read_topics

    params = read_rig_file(rig_file)
    rig = rig_section(params)
    law = build_law(rig, params, controller)
    ns = rig.namespace
    wanted = [f"{ns}/state", f"{ns}/pressure/measured", f"{ns}/reference", f"{ns}/pressure/setpoint"]
    data = read_topics(bag, wanted)
    if missing := [topic for topic in wanted if topic not in data]:
        raise ReplayError(
            f"{bag}: no {', '.join(missing)} in the bag (openloop compares the law with the recorded run; "
            f"namespace {ns!r} is the rig file's)"
        )
    from pam_tools.bags.runs import Aligned

    pressures, references, setpoints = (
        Aligned(data[f"{ns}/{t}"].messages) for t in ("pressure/measured", "reference", "pressure/setpoint")
    )
    rows: list[tuple[float, float, float]] = []  # (t_s, recorded, replayed) setpoint of chamber 0
    from pam_interfaces import messages

    for k, state in enumerate(data[f"{ns}/state"].messages):
        stamp = messages.stamp_ns(state.header.stamp)
        pressure, reference, recorded = pressures.at(stamp), references.at(stamp), setpoints.at(stamp)
        if pressure is None or reference is None or recorded is None:
            continue
        measurement = Measurement(
            np.asarray(state.position),
            np.asarray(state.velocity),
            np.asarray(state.effort),
            np.asarray(pressure.effort),
        )
        point = reference.points[0]
        if k == 0 or not rows:
            law.reset(measurement, np.asarray(recorded.effort))
        command = law.compute(
            stamp / 1e9,
            measurement,
            Reference(np.asarray(point.positions), np.asarray(point.velocities), np.asarray(point.accelerations)),
        )
        rows.append((stamp / 1e9, float(recorded.effort[0]), float(command[0])))
    if not rows:
        raise ReplayError(f"{bag}: no tick with state, pressure, reference and setpoint in {ns}")
    table = np.array(rows)
    diff = table[:, 2] - table[:, 1]
    if out is not None:
        with out.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["t_s", "recorded_setpoint_pa", f"{controller}_command_pa"])
            writer.writerows(rows)
    return {
        "ticks": float(len(rows)),
        "rmse_pa": float(np.sqrt(np.mean(diff**2))),
        "max_abs_pa": float(np.abs(diff).max()),
    }


def play(bag: Path, rate: float, step: bool, topics: list[str], remaps: dict[str, str]) -> int:
    """Publish the bag's messages (raw CDR) into the live graph; returns how many were sent.

    Checks everything first (bag complete, topics and remaps valid, command topics safe):
    ReplayError before any node exists.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from pam_ros.endpoints import message_class
    from pam_ros.qos import STREAM_QOS

    verify_bag(bag)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        recorded = sorted({c.topic for c in reader.connections})
    chosen, skipped = plan(recorded, topics, remaps)
    if skipped:
        print(
            f"pam-replay: not publishing the command topics {', '.join(skipped)} (name one in --topics and "
            "--remap it out of its namespace to replay it)",
            file=sys.stderr,
        )
    import rclpy

    rclpy.init(args=[])  # not sys.argv: rcl would read `--remap A:=B` as a (deprecated) global remap rule
    node = rclpy.create_node("pam_replay")
    sent = 0
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
            connections = [c for c in reader.connections if c.topic in chosen]
            publishers = {}
            for c in connections:
                publishers[c.topic] = node.create_publisher(
                    message_class(c.msgtype), remaps.get(c.topic, c.topic), STREAM_QOS
                )
            deadline = time.monotonic() + 10.0  # wait for someone to listen (reliable, volatile QoS)
            while time.monotonic() < deadline and any(p.get_subscription_count() < 1 for p in publishers.values()):
                time.sleep(0.05)
            refuse_live_rig_subscribers(
                node,
                [remaps.get(t, t) for t in publishers if command_namespace(t) or command_namespace(remaps.get(t, t))],
                matched={remaps.get(t, t): p.get_subscription_count() for t, p in publishers.items()},
            )
            refuse_live_publishers(node, [remaps.get(t, t) for t in publishers])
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


def build_parser() -> argparse.ArgumentParser:
    """pam-replay's command line (the docs' reference lists it from here)."""
    parser = OneLineParser(prog="pam-replay", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_play = sub.add_parser("play", help="publish a recorded run again, at its pace or stepped")
    p_play.add_argument("bag", type=Path, help="a rosbag2/MCAP directory (pam-run's <out>/bag)")
    p_play.add_argument("--rate", type=positive_number, default=1.0, help="speed factor (> 0)")
    p_play.add_argument("--step", action="store_true", help="as fast as acknowledged, /clock from the bag")
    p_play.add_argument("--topics", default="", help="comma-separated topics (default: all)")
    p_play.add_argument(
        "--remap", action="append", default=[], metavar="FROM:=TO", help="publish topic FROM as TO (repeatable)"
    )
    p_open = sub.add_parser("openloop", help="a law's commands on a recorded run against the recorded setpoints")
    p_open.add_argument("bag", type=Path, help="a rosbag2/MCAP directory (pam-run's <out>/bag)")
    p_open.add_argument("rig", type=Path, help="the rig file holding the law's block")
    p_open.add_argument("--controller", required=True, help="the controller block to replay (e.g. cftoc)")
    p_open.add_argument("--out", type=Path, help="CSV of t, recorded and replayed setpoint (default: none)")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    from pam_interfaces.config import ConfigError

    try:
        if args.command == "openloop":
            verify_bag(args.bag)
            try:
                result = openloop(args.bag, args.rig, args.controller, args.out)
            except (ReplayError, ConfigError):
                raise
            except Exception as err:  # a verified file can still hold undecodable messages: one line
                detail = " ".join(str(err).split())[:300]
                raise ReplayError(f"{args.bag}: cannot read it: {type(err).__name__}: {detail}") from None
            print(
                f"{args.controller} on {args.bag}: {result['ticks']:.0f} ticks, command vs recorded setpoint: "
                f"RMSE {result['rmse_pa']:.1f} Pa, max {result['max_abs_pa']:.1f} Pa"
            )
            return
        remaps = parse_remaps(args.remap)
        topics = [t for t in args.topics.split(",") if t]
        count = play(args.bag, args.rate, args.step, topics, remaps)
    except (ReplayError, BagError, ConfigError) as err:
        print(f"pam-replay: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"published {count} messages", file=sys.stderr)


if __name__ == "__main__":
    main()
