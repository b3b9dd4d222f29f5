"""The parameter services of the loop process's nodes, served from a process of their own.

A parameter request is taken and converted to Python objects by rclpy before any callback can
refuse it: a `get_parameters` naming 200,000 parameters holds the taking process's GIL for 30-80 ms
on a 2-core PC, 30-80 missed periods at 1 kHz had the loop process taken it. Here it costs another
process's time instead. The loop's nodes are frozen without parameter services
(`pam_ros.params.freeze_parameters(node, serve=False)`), and this process serves the same six
services under their names (`/pam/plant_sim/get_parameters`, ...), bounded per request
(`pam_ros.param_service`), answering from the parameters each node had when the loop started:
they are read-only for the run, so a copy is what the node applies (`ros2 param get`, `describe`,
`list` and `dump` see the node's own values; every `set` is refused as read-only).

Each served node's parameters sit on a hidden node of this process (`/pam/_plant_sim_parameters`:
a leading underscore keeps it out of `ros2 node list`); the loop process starts this one
(`start_param_host`) with a JSON file of them, and it ends with the loop process (PR_SET_PDEATHSIG)
or on SIGINT / SIGTERM.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

_PR_SET_PDEATHSIG = 1
READY_LINE = "parameters served"
HOST_NICENESS = 10  # below the loop process, which it serves


def parameter_table(node: Any) -> list[dict[str, Any]]:
    """A node's parameters as JSON-able rows: name, ROS parameter type, value."""
    rows = []
    for name, parameter in sorted(node.get_parameters_by_prefix("").items()):
        value = parameter.value
        if hasattr(value, "tolist"):  # arrays of a primitive type come back as array.array / numpy
            value = value.tolist()
        elif isinstance(value, (tuple, bytes)) or type(value).__name__ == "array":
            value = list(value)
        rows.append({"name": name, "type": int(parameter.type_), "value": value})
    return rows


def write_spec(path: Path, namespace: str, parent_pid: int, nodes: Mapping[str, Sequence[Mapping[str, Any]]]) -> None:
    """The host's input: the namespace, the loop process's pid and each node's parameter table."""
    path.write_text(json.dumps({"namespace": namespace, "parent_pid": parent_pid, "nodes": nodes}))


def start_param_host(spec_path: Path) -> subprocess.Popen[bytes]:
    """Start the host beside the loop (its output in the loop's log); it says READY_LINE once serving."""
    return subprocess.Popen([sys.executable, "-m", "pam_loop.param_host", str(spec_path)], stdin=subprocess.DEVNULL)


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent_pid:  # the loop died before the prctl took effect
        raise SystemExit(0)


def serve(spec: Mapping[str, Any]) -> int:
    """Serve the spec's nodes' parameters until SIGINT / SIGTERM (or the loop process's death)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pam_ros.param_service import BoundedParameterService
    from pam_ros.params import read_only

    rclpy.init(args=["--ros-args", "-p", "start_type_description_service:=false"])
    namespace = str(spec["namespace"])
    executor = SingleThreadedExecutor()
    hosts = []
    for node_name, rows in spec["nodes"].items():
        host = rclpy.create_node(
            f"_{node_name}_parameters",
            namespace=namespace,
            start_parameter_services=False,
        )
        for row in rows:
            if host.has_parameter(row["name"]):  # rclpy's own: use_sim_time gets the loop's value
                if host.describe_parameter(row["name"]).read_only:
                    continue  # start_type_description_service: rclpy declares it read-only
                host.undeclare_parameter(row["name"])
            value = Parameter(row["name"], Parameter.Type(row["type"]), row["value"]).value
            host.declare_parameter(row["name"], value, read_only(), ignore_override=True)
        hosts.append((host, BoundedParameterService(host, served_as=node_name)))
        executor.add_node(host)
    print(f"{READY_LINE}: {', '.join(spec['nodes'])} in {namespace}", flush=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for host, _ in hosts:
            host.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def main() -> None:
    path = Path(sys.argv[1])
    spec = json.loads(path.read_text())
    path.unlink(missing_ok=True)
    _die_with_parent(int(spec["parent_pid"]))
    # below the loop process it serves: an ordinary process (not the FIFO 1 that `--rt-priority` gives the
    # rest of the loop process), niced; its start-up (rclpy's imports, ~1 s of CPU) must not take the loop's core
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.nice(HOST_NICENESS)
    raise SystemExit(serve(spec))


if __name__ == "__main__":
    main()
