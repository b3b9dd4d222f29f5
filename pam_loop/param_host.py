"""The parameter services of the loop process's nodes, served from a process of their own.

A parameter request is taken and converted to Python objects by rclpy before any callback can
refuse it: a `get_parameters` naming 200,000 parameters holds the taking process's GIL for 30-80 ms
on a 2-core PC, 30-80 missed periods at 1 kHz if the loop process took it. Here it costs another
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

import contextlib
import ctypes
import json
import os
import select
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from typing import Any

_PR_SET_PDEATHSIG = 1
READY_LINE = "parameters served"
READY_TIMEOUT_S = 20.0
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


class ParamHost:
    """The host process, seen from the loop process: started early (its imports, about a second, overlap
    the loop's own start-up), handed the nodes' parameters once they are made, waited for before tick 0
    (its start-up, CPU and discovery traffic, would otherwise fall on the first ticks)."""

    def __init__(self) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "pam_loop.param_host", str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    def serve(self, namespace: str, nodes: Mapping[str, Sequence[Mapping[str, Any]]]) -> None:
        """Hand over what to serve (one JSON line on the host's stdin)."""
        assert self.process.stdin is not None
        with contextlib.suppress(BrokenPipeError):
            self.process.stdin.write(json.dumps({"namespace": namespace, "nodes": nodes}) + "\n")
            self.process.stdin.close()

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> str:
        """'' once the host serves, else why not (the run goes on without parameter services)."""
        assert self.process.stdout is not None
        ready, _, _ = select.select([self.process.stdout], [], [], timeout_s)
        line = self.process.stdout.readline() if ready else ""
        self.process.stdout.close()
        if READY_LINE in line:
            return ""
        return f"the parameter host did not start ({line.strip() or f'no answer in {timeout_s:g} s'})"

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()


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
    print(f"{READY_LINE}: {', '.join(spec['nodes'])} in {namespace}", file=sys.stderr, flush=True)  # the log
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (the loop closed its end after that line)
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
    """`python -m pam_loop.param_host LOOP_PID`: what to serve comes as one JSON line on stdin."""
    _die_with_parent(int(sys.argv[1]))
    # below the loop process it serves: an ordinary process (not the FIFO 1 that `--rt-priority` gives the
    # rest of the loop process), niced
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.nice(HOST_NICENESS)
    import rclpy  # noqa: F401 (imported while the loop process makes its nodes: the second it takes)

    line = sys.stdin.readline()
    if not line:
        raise SystemExit(0)  # the loop ended before its nodes were made
    raise SystemExit(serve(json.loads(line)))


if __name__ == "__main__":
    main()
