"""`recorder`: every topic of the graph into a rosbag2/MCAP directory, raw (no deserialization).

Log time is the header stamp (sim time) in lockstep, so two runs give identical bags;
in realtime it is the receive time. The run's context (rig YAML, every node's
parameters, controller, scenario, seed, versions, wall start time) goes into
metadata.yaml `custom_data` and an MCAP metadata record. A chunk is flushed every
`bag.flush_period_s` (default 0.5 s wall), so SIGKILL loses at most that; SIGINT and
SIGTERM close the bag completely.

Provenance: a topic one node of the run publishes (state, pressure/measured, /clock: the plant;
pressure/applied, active_controller: the regulator; reference) is bound to its first publisher,
as the regulator binds its clock (`pam_control.senders`); a second live publisher's messages (a
stray node, a replayed bag) are kept under `<namespace>/foreign/<topic>` and counted
(`pam_ros.provenance`), so the
run's own topics, which pam-analyze and pam-run's summary read, hold only the run's own data.

Throughput: the subscriptions live on a helper node the executor never sees, and a steady
timer (`bag.drain_period_s`, 10 ms) drains each one with `take_message` until empty: one
executor wake-up per batch instead of one per message (the per-callback cost of rclpy's
executor is what limits a recorder in Python).
"""

from __future__ import annotations

import json
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.node import Node

from pam_interfaces import topics
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import rig_section
from pam_ros import rclpy_private
from pam_ros.barrier import GraphBarrier
from pam_ros.endpoints import Endpoints, message_class, subscribed_by, wall_timer
from pam_ros.params import node_kwargs, node_parameters, parameter
from pam_ros.provenance import RunPublisher
from pam_ros.qos import qos
from pam_ros.runner import NodeSpec, run_nodes
from pam_tools.bags.bag import BagWriter, qos_profiles

STAMPED_AT_START = {topics.JOINT_STATE, topics.TRAJECTORY, topics.DIAGNOSTIC_ARRAY, topics.CLOCK_TYPE}


def header_stamp_ns(data: bytes) -> int:
    """Stamp of a CDR message whose first field is a builtin_interfaces/Time (or Header)."""
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


class RecorderNode(Node):
    """Raw subscriptions on every contract topic, written as they arrive."""

    def __init__(self) -> None:
        super().__init__("recorder", **node_kwargs())
        parameters = node_parameters(self)
        self.rig = rig_section(parameters)
        self.lockstep = self.rig.timing.lockstep
        directory = Path(str(parameter(self, "bag.directory", f"bag_{time.strftime('%Y%m%d_%H%M%S')}")))
        context_file = str(parameter(self, "run.context_file", ""))
        context = json.loads(Path(context_file).read_text()) if context_file else {}
        context.setdefault("rig_parameters_json", json.dumps(parameters))
        context.setdefault("wall_start_time", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        custom = {k: v if isinstance(v, str) else json.dumps(v) for k, v in context.items()}
        try:
            self.writer = BagWriter(
                directory,
                str(parameter(self, "bag.compression", "zstd")),
                int(parameter(self, "bag.chunk_size", 256 * 1024)),
                custom,
            )
        except OSError as err:  # an existing bag (never overwritten), an unwritable directory
            raise ConfigError("bag.directory", f"{directory}: {err.strerror or err}") from None
        self.writer.add_metadata("pam_rigs.run", custom)
        self.barrier = GraphBarrier(
            self, "recorder", self.rig.namespace, lockstep=self.rig.timing.lockstep, on_ready=self._graph_started
        )
        self._sources: list[RunPublisher] = []
        self.subscriptions_by_topic = {}
        # The helper node ignores the process's --ros-args: a launch file's `name="recorder"` is a
        # `-r __node:=recorder` remap that rcl applies to every node of the process, which would give
        # two nodes named /pam/recorder. Its name follows the recorder's own instead.
        self._io = rclpy.create_node(
            f"{self.get_name()}_io",
            namespace=self.get_namespace(),
            use_global_arguments=False,
            parameter_overrides=[],
            automatically_declare_parameters_from_overrides=False,
            start_parameter_services=False,  # no parameters to serve; a stray could set its use_sim_time
        )
        self._drains: list[tuple[Any, Any]] = []
        self.foreign: dict[str, int] = {}  # topic -> messages of a second publisher, kept under foreign/
        endpoints = Endpoints()  # raw readers on the helper node: not `role_endpoints` (data loop, typed)
        for entry in subscribed_by("recorder", lockstep=self.rig.timing.lockstep):  # every topic of the contract
            name = topics.resolve(self.rig.namespace, entry.name)
            profile = qos(entry.qos)
            self.writer.add_topic(
                name,
                entry.msg_type,
                qos_profiles(reliable=True, transient_local=entry.qos == "latched", depth=profile.depth),
            )
            stamped = entry.msg_type in STAMPED_AT_START
            sub = self._io.create_subscription(
                message_class(entry.msg_type), name, lambda _msg: None, qos(entry.qos, reader=True), raw=True
            )
            self.subscriptions_by_topic[name] = sub
            single = entry.publisher in topics.SINGLE_NODE_ROLES
            self._drains.append((sub, self._writer_callback(name, stamped, entry if single else None)))
            endpoints.subscriptions[entry.name] = sub
        self.barrier.watch(endpoints)  # operator topics (publisher "*") want no publisher: never missing
        self.storage_error: OSError | None = None  # a full disk or an I/O error: recording stops, the node ends
        self.dropped = 0  # messages taken after a storage error (not written)
        self.exit_code = 0
        self.flush_timer = wall_timer(self, float(parameter(self, "bag.flush_period_s", 0.5)), self.flush)
        # 10 ms: up to 200 messages per topic at 20k msg/s, well inside the 1000-deep reader history,
        # and a light load on the 2 cores the lockstep loop also needs
        self.drain_timer = wall_timer(self, float(parameter(self, "bag.drain_period_s", 0.01)), self.drain)
        self.get_logger().info(f"recording to {directory}")

    def _graph_started(self) -> None:
        """Every role said graph_ready: each single-node topic's listed node of the role's name is its source."""
        for source in self._sources:
            source.graph_started()

    def drain(self) -> None:
        """Write everything the subscriptions hold, topic by topic (count it once writing failed)."""
        for sub, write in self._drains:
            for data, info in rclpy_private.take_all(sub, raw=True):
                if self.storage_error is not None:
                    self.dropped += 1
                    continue
                try:
                    write(data, info)
                except OSError as err:
                    self._failed(err)

    def flush(self) -> None:
        """Push the open chunk to the file (bounds what a crash loses)."""
        if self.storage_error is None:
            try:
                self.writer.flush()
            except OSError as err:
                self._failed(err)

    def _failed(self, err: OSError) -> None:
        """Writing the bag failed (ENOSPC, EIO, EFBIG): stop writing, end the node non-zero."""
        self.storage_error = err
        self.exit_code = 3
        self.get_logger().error(f"cannot write the bag: {err.strerror or err}; recording stopped")

    def _writer_callback(
        self, topic: str, stamped: bool, single: topics.TopicSpec | None
    ) -> Callable[[bytes, Any], None]:
        """The writer of one topic; `single`: its spec if one node of the run publishes it (provenance)."""
        clock = self.get_clock()
        lockstep = self.lockstep
        if single is None:

            def write(data: bytes, _info: Any) -> None:
                self.writer.write(
                    topic, header_stamp_ns(data) if (stamped and lockstep) else clock.now().nanoseconds, data
                )

            return write
        foreign = topics.foreign_topic(self.rig.namespace, single.name)
        source = RunPublisher(
            self._io,
            topic,
            single.name,
            self.rig.namespace,
            f"its messages are kept under {foreign}, out of the run's record",
        )
        self._sources.append(source)

        def write_checked(data: bytes, info: Any) -> None:
            log_time = header_stamp_ns(data) if (stamped and lockstep) else clock.now().nanoseconds
            if source.accepts(info):
                self.writer.write(topic, log_time, data)
            else:
                self._write_foreign(foreign, single, log_time, data)

        return write_checked

    def _write_foreign(self, name: str, entry: topics.TopicSpec, log_time: int, data: bytes) -> None:
        if name not in self.writer.topics:
            self.writer.add_topic(name, entry.msg_type, qos_profiles(reliable=True, transient_local=False, depth=1000))
        self.writer.write(name, log_time, data)
        self.foreign[name] = self.foreign.get(name, 0) + 1

    def close(self) -> None:
        self.drain()
        if self.storage_error is None:
            try:
                self.writer.close()
            except OSError as err:
                self._failed(err)
        self._io.destroy_node()
        counts = {t.name: t.count for t in self.writer.topics.values()}
        if self.storage_error is None:
            self.get_logger().info(f"bag closed: {yaml.safe_dump(counts, default_flow_style=True).strip()}")
            if self.foreign:
                self.get_logger().warning(f"kept apart, from second publishers: {self.foreign}")
            return
        self.writer.abandon()
        directory = self.writer.directory
        # one line for pam-run to show: what happened, what is kept, what to do
        print(
            f"error: cannot write the bag {directory}: {self.storage_error.strerror or self.storage_error}; "
            f"recording stopped after {sum(counts.values())} messages ({self.dropped} more dropped); no "
            f"metadata.yaml (the run context is in the MCAP's metadata record and the run directory's "
            f"context.json): `pam-bag repair {directory}` once there is space",
            file=sys.stderr,
            flush=True,
        )


NODE_SPEC = NodeSpec(RecorderNode, finished=lambda n: n.storage_error is not None, close=lambda n: n.close())


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
