"""A stray floods the parameter services of a running graph: what it sent, how fast it was answered.

    .venv/bin/python bench/param_flood.py --domain 42 [--nodes /pam/plant_sim /pam/regulator /pam/pid]
        [--names 200000] [--rate-hz 2] [--seconds 10] [--service get_parameters]

Against a graph already running on `--domain` (e.g. a `pam-run` or the realtime loop bench, started
beside this), an rclpy node named `param_flood` sends to each of `--nodes`, `--rate-hz` times a
second for `--seconds`, one request of `--service` (get_parameters, describe_parameters or
get_parameter_types) naming `--names` parameters: `rig.limits.pressure_max_pa` each time (a node
that answers looks every one up), or with `--undeclared` half of them names no node has.

Bounded: at most `--max-calls` requests in all, at most `--outstanding` unanswered per node (a
request not sent for that is counted as skipped), every answer awaited at most `--timeout` s
after the end. Printed per node: requests sent, answered, skipped, the values in the answers
(0: refused, as `pam_ros.param_service` refuses a request over its bounds), answer latency
(from the call to the answer) median / 95th percentile / max, and the achieved send rate (each
request is serialized in this process first: ~0.2 s per 200,000 names on the 2-core box).
Figures, not pass/fail; the control loop's side is read from its own bench or the run's bag.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

SERVICES = ("get_parameters", "describe_parameters", "get_parameter_types")
MAX_NAMES = 2_000_000
MAX_CALLS = 100_000


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--domain", type=int, required=True, help="ROS_DOMAIN_ID of the running graph")
    parser.add_argument("--nodes", nargs="+", default=["/pam/plant_sim", "/pam/regulator", "/pam/pid"])
    parser.add_argument("--names", type=int, default=200_000, help="names per request")
    parser.add_argument("--rate-hz", type=float, default=2.0, help="requests per second to each node")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--service", choices=SERVICES, default="get_parameters")
    parser.add_argument("--undeclared", action="store_true", help="every other name one no node has")
    parser.add_argument("--max-calls", type=int, default=1000, help="requests in all, at most")
    parser.add_argument("--outstanding", type=int, default=20, help="unanswered requests per node, at most")
    parser.add_argument("--timeout", type=float, default=30.0, help="s to wait for answers after the end")
    args = parser.parse_args()
    checks = {
        "--names": 0 < args.names <= MAX_NAMES,
        "--rate-hz": 0.0 < args.rate_hz <= 1000.0,
        "--seconds": 0.0 < args.seconds <= 600.0,
        "--max-calls": 0 < args.max_calls <= MAX_CALLS,
        "--outstanding": 0 < args.outstanding <= 1000,
        "--timeout": 0.0 < args.timeout <= 600.0,
        "--domain": 0 <= args.domain <= 232,
    }
    for flag, ok in checks.items():
        if not ok:
            parser.error(f"{flag} out of range: {getattr(args, flag[2:].replace('-', '_'))}")
    return args


def request_of(service: str, names: int, undeclared: bool) -> tuple[Any, Any]:
    """The service type and one request naming `names` parameters."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters, GetParameterTypes

    srv_type = {"get_parameters": GetParameters, "describe_parameters": DescribeParameters}.get(
        service, GetParameterTypes
    )
    listed = [f"rig.limits.pressure_max_pa{f'.x{i}' if undeclared and i % 2 else ''}" for i in range(names)]
    return srv_type, srv_type.Request(names=listed)


def answered_values(response: Any) -> int:
    for field in ("values", "descriptors", "types"):
        if hasattr(response, field):
            return len(getattr(response, field))
    return -1


class Target:
    """One node's client and what was sent to it and answered."""

    def __init__(self, node: Any, srv_type: Any, name: str, service: str) -> None:
        self.name = name
        self.client = node.create_client(srv_type, f"{name}/{service}")
        self.pending: list[tuple[Any, float]] = []
        self.sent = self.skipped = 0
        self.latencies: list[float] = []
        self.values: list[int] = []

    def send(self, request: Any, outstanding: int) -> None:
        if len(self.pending) >= outstanding:
            self.skipped += 1
            return
        started = time.monotonic()
        self.pending.append((self.client.call_async(request), started))
        self.sent += 1

    def collect(self) -> None:
        still = []
        for future, started in self.pending:
            if future.done():
                self.latencies.append(time.monotonic() - started)
                self.values.append(answered_values(future.result()))
            else:
                still.append((future, started))
        self.pending = still

    def row(self) -> str:
        lat = np.asarray(self.latencies) * 1e3
        stats = f"{np.median(lat):.1f} | {np.percentile(lat, 95):.1f} | {lat.max():.1f}" if lat.size else "- | - | -"
        values = sorted(set(self.values))
        return (
            f"| {self.name} | {self.sent} | {len(self.latencies)} | {self.skipped} | {values} | {stats} |"
            f" {len(self.pending)} |"
        )


def main() -> None:
    args = arguments()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    import rclpy

    rclpy.init()
    node = rclpy.create_node("param_flood")
    srv_type, request = request_of(args.service, args.names, args.undeclared)
    targets = [Target(node, srv_type, name, args.service) for name in args.nodes]
    deadline = time.monotonic() + 10.0
    while not all(t.client.service_is_ready() for t in targets):
        if time.monotonic() > deadline:
            missing = [t.name for t in targets if not t.client.service_is_ready()]
            raise SystemExit(f"param_flood: no {args.service} service of {missing} on domain {args.domain}")
        rclpy.spin_once(node, timeout_sec=0.05)
    started = time.monotonic()
    rounds = 0
    while time.monotonic() - started < args.seconds and rounds * len(targets) < args.max_calls:
        for target in targets:
            target.send(request, args.outstanding)
        rounds += 1
        next_round = started + rounds / args.rate_hz
        while time.monotonic() < next_round:
            rclpy.spin_once(node, timeout_sec=max(0.0, min(0.01, next_round - time.monotonic())))
            for target in targets:
                target.collect()
    sending_s = time.monotonic() - started
    end = time.monotonic() + args.timeout
    while any(t.pending for t in targets) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
        for target in targets:
            target.collect()
    sent = sum(t.sent for t in targets)
    print(
        f"{args.service}, {args.names} names per request, {args.rate_hz:g}/s per node for {args.seconds:g} s: "
        f"{sent} sent in {sending_s:.2f} s ({sent / sending_s:.2f}/s achieved), domain {args.domain}"
    )
    print("| node | sent | answered | skipped | values per answer | latency ms median | p95 | max | unanswered |")
    print("|---|---|---|---|---|---|---|---|---|")
    for target in targets:
        print(target.row())
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
