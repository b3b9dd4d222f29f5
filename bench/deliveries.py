"""Message deliveries per control period (publisher -> each reader), counted from a running graph.

    .venv/bin/python bench/deliveries.py [--rig single_pam] [--seconds 3] [--domain-id 16]

Runs `pam-run` once in lockstep and once in realtime, one process per node (`--layout nodes`: the
one-process loop, realtime's default, has no delivery inside the period). While it runs, a
probe node lists every topic of the graph and the nodes reading it (`get_subscriptions_info_by_topic`,
polled every 0.2 s; the time source's `/clock` readers of use_sim_time nodes included); after
it, the bag's message count per topic (metrics.json) over the ticks gives messages per period.
Deliveries per period = messages per period x readers. A delivery is on the critical path when
the next tick waits for it: lockstep plant -> controller (state, pressures) -> regulator (state,
setpoint) -> plant (applied); realtime the same chain from a plant tick to the applied pressure
the next tick uses (realtime ticks run on the wall clock: the regulator reads no state there,
`topics.GRAPH`).
Only messages stamped within the run (first to last state) count; topics without a stamp
(active_controller) count whole.
`/rosout` and `/parameter_events` are not in the bag and not per period (logs are throttled,
parameters are set at start-up): not counted. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = "deliveries_probe"

# (topic without namespace, reader role) pairs the next tick waits for
CRITICAL = {
    "lockstep": {
        ("state", "controller"),
        ("pressure/measured", "controller"),
        ("state", "regulator"),
        ("pressure/setpoint", "regulator"),
        ("pressure/applied", "plant"),
    },
    "realtime": {
        ("state", "controller"),
        ("pressure/measured", "controller"),
        ("pressure/setpoint", "regulator"),
        ("pressure/applied", "plant"),
    },
}


def role_of(node: str) -> str:
    """The role of a node by its name (`/pam/plant_sim` -> plant, a controller block -> controller)."""
    name = node.rsplit("/", 1)[-1]
    if name.startswith("plant") or name == "rig_host":
        return "plant"
    if name.startswith("recorder"):
        return "recorder"
    if name in ("regulator", "reference"):
        return name
    return "controller"


def in_run_counts(bag: Path) -> dict[str, int]:
    """Messages per topic stamped from the first to the last state (start-up and shutdown left out:
    in realtime the regulator's watchdog publishes every half period before the plant's first tick
    and after its last one)."""
    from pam_interfaces import messages
    from pam_tools.bags.bag import read_topics

    series = read_topics(bag)
    stamps = [messages.stamp_ns(m.header.stamp) for m in series["/pam/state"].messages]
    first, last = min(stamps), max(stamps)
    counts = {}
    for topic, entry in series.items():
        n = 0
        for msg in entry.messages:
            stamp = msg.clock if hasattr(msg, "clock") else getattr(getattr(msg, "header", None), "stamp", None)
            n += stamp is None or first <= messages.stamp_ns(stamp) <= last
        counts[topic] = n
    return counts


def count(rig: str, mode: str, seconds: float, domain: int) -> list[tuple[str, str, list[str], float, float, float]]:
    """Rows (topic, publishers, reader roles, messages per period, deliveries per period, of them critical)."""
    import rclpy

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    readers: dict[str, set[str]] = {}
    writers: dict[str, set[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "pam_tools.run.cli", str(ROOT / "config" / f"{rig}.yaml"), "--mode", mode]
        command += ["--duration", str(seconds), "--out", str(out), "--domain-id", str(domain), "--quiet"]
        command += ["--min-controlled", "0"]  # deliveries are counted whoever drove
        if mode == "realtime":
            command += ["--layout", "nodes"]
        run = subprocess.Popen(command, env=env)
        rclpy.init()
        probe = rclpy.create_node(PROBE)
        try:
            while run.poll() is None:
                for topic, _types in probe.get_topic_names_and_types():
                    for info, table in (
                        (probe.get_subscriptions_info_by_topic(topic), readers),
                        (probe.get_publishers_info_by_topic(topic), writers),
                    ):
                        names = {
                            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                            for i in info
                            if i.node_name != PROBE and "UNKNOWN" not in i.node_name  # not yet named by discovery
                        }
                        table.setdefault(topic, set()).update(names)
                time.sleep(0.2)
        finally:
            probe.destroy_node()
            rclpy.shutdown()
        if run.returncode != 0:
            raise SystemExit(f"pam-run exited {run.returncode}")
        counts = in_run_counts(out / "bag")
    ticks = counts["/pam/state"]
    rows = []
    for topic, n in sorted(counts.items()):
        roles = sorted(role_of(r) for r in readers.get(topic, set()))
        per_period = n / ticks
        short = topic.removeprefix("/pam/")
        critical = sum(per_period for r in roles if (short, r) in CRITICAL[mode])
        publishers = ", ".join(sorted({role_of(w) for w in writers.get(topic, set())})) or "-"
        rows.append((topic, publishers, roles, per_period, per_period * len(roles), critical))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rig", default="single_pam")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--domain-id", type=int, default=16)
    parser.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    args = parser.parse_args()
    for mode in ("lockstep", "realtime") if args.mode == "both" else (args.mode,):
        rows = count(args.rig, mode, args.seconds, args.domain_id)
        print(f"\n{args.rig}, {mode}, one process per node:")
        print("| topic | publisher | readers | messages per period | deliveries per period | on the critical path |")
        print("|---|---|---|---|---|---|")
        for topic, publishers, roles, per_period, deliveries, critical in rows:
            print(
                f"| {topic} | {publishers} | {', '.join(roles) or '-'} | {per_period:.3f} | {deliveries:.3f} "
                f"| {critical:.3f} |"
            )
        total = sum(r[4] for r in rows)
        critical = sum(r[5] for r in rows)
        off = total - critical
        print(f"total: {total:.2f} deliveries per period, {critical:.2f} on the critical path, {off:.2f} off it")


if __name__ == "__main__":
    main()
