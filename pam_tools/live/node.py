"""`pam-live`: a running rig in Foxglove, over the Foxglove WebSocket protocol (foxglove-sdk).

    pam-live config/single_pam.yaml [--port 8765] [--host 127.0.0.1]     # beside a running graph
    ros2 run pam_rigs pam-live --ros-args -r __ns:=/pam --params-file <rig.yaml> -p live.port:=8765
    pam-run <rig.yaml> --live [PORT]                                       # started with the run

Then in the Foxglove app: open connection -> Foxglove WebSocket -> ws://<host>:8765, and import
the rig's layout `config/foxglove/<rig>.json`.

What it serves (see `pam_tools.live.view`): every contract topic as raw CDR with its ros2msg
schema, taken with raw subscriptions like the recorder's (no per-message deserialisation:
the bytes received are the bytes sent), `<ns>/live/signals` (output, reference, pressures in
mm / deg / N / bar, decoded at most `live.signals_rate_hz` per second and only while a client
watches it) and `<ns>/live/diagnostics` (the /diagnostics values as numbers). Log times are
header stamps (simulation time in lockstep), and the server time follows them.

Operator actions, for the run's namespace only and checked before they reach the rig:
client publishing on `<ns>/select_controller` (a controller block of the rig, `name` or
`name@t`) and `<ns>/emergency_stop` (std_msgs/Bool); services `<ns>/regulator/reset`,
`<ns>/regulator/release_stop` and `<ns>/regulator/emergency_stop` (std_srvs/Trigger, JSON),
forwarded to the regulator's services (the e-stop to the `emergency_stop` topic, waiting for
the acknowledgement, where the regulator offers no such service; a service stop needs
release_stop before reset). It binds to 127.0.0.1 unless told otherwise: anyone
who reaches the port can stop the rig.

Long because: one node, whose Foxglove server threads and ROS readers share its state under one
lock; the pure parts (schemas, checks, units) are in `pam_tools.live.view`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import foxglove
import rclpy
from foxglove.websocket import (
    Capability,
    ChannelView,
    ClientChannel,
    MessageSchema,
    Service,
    ServiceRequest,
    ServiceSchema,
    StatusLevel,
    WebSocketServer,
)
from rclpy.client import Client
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from pam_interfaces import topics
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import rig_section
from pam_ros import rclpy_private
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.endpoints import message_class, wall_timer
from pam_ros.params import node_kwargs, node_parameters, parameter
from pam_ros.provenance import RunPublisher
from pam_ros.qos import qos
from pam_ros.runner import NodeSpec, run_nodes
from pam_tools.bags.bag import message_definition
from pam_tools.bags.recorder_node import header_stamp_ns
from pam_tools.live.view import (
    DIAGNOSTICS,
    OPERATOR_TOPICS,
    SIGNALS,
    OperatorError,
    RateLimiter,
    decode_json_payload,
    diagnostic_values,
    diagnostics_schema,
    forwarded_topics,
    live_port,
    operator_topic,
    operator_value,
    signals_message,
    signals_schema,
)

ESTOP_SERVICE = "regulator/emergency_stop"
DRAIN_PERIOD_S = 0.01  # as the recorder: one wake-up per batch, well inside the 1000-deep reader history
SERVICE_TIMEOUT_S = 3.0
WATCH_PERIOD_S = 0.1  # outside a run's roles: how soon a client's subscription gets its readers
RECENT_TICKS = 8  # per data topic: enough to find one tick with state, reference, setpoint and applied
_OPERATOR_TYPES: dict[str, type[String] | type[Bool]] = {topics.SELECT_CONTROLLER: String, topics.EMERGENCY_STOP: Bool}
TriggerClient = Client[Trigger.Request, Trigger.Response]


def _trigger_schema() -> ServiceSchema:
    """std_srvs/Trigger with JSON request and response, what Foxglove's Service Call panel sends."""
    request = foxglove.Schema(
        name="std_srvs/srv/Trigger_Request", encoding="jsonschema", data=json.dumps({"type": "object"}).encode()
    )
    response = foxglove.Schema(
        name="std_srvs/srv/Trigger_Response",
        encoding="jsonschema",
        data=json.dumps(
            {"type": "object", "properties": {"success": {"type": "boolean"}, "message": {"type": "string"}}}
        ).encode(),
    )
    return ServiceSchema(
        "std_srvs/srv/Trigger",
        request=MessageSchema(encoding="json", schema=request),
        response=MessageSchema(encoding="json", schema=response),
    )


class LiveNode(Node):
    """Contract topics -> Foxglove channels; Foxglove client messages and services -> the rig."""

    def __init__(self) -> None:
        super().__init__("live", **node_kwargs())
        parameters = node_parameters(self)
        self.rig = rig_section(parameters)
        self.controllers = sorted(parameters.get("controllers", {}))
        self.lockstep = self.rig.timing.lockstep
        ns = self.rig.namespace
        host, port, rate_hz = self._server_parameters()
        self.names = {
            t: topics.resolve(ns, t)
            for t in (topics.STATE, topics.REFERENCE, topics.SETPOINT, topics.APPLIED, topics.MEASURED)
        }
        self._lock = threading.Lock()  # state shared with the server's threads
        self._recent: dict[str, dict[int, bytes]] = {name: {} for name in self.names.values()}  # topic -> stamp -> raw
        self._latest_stamp_ns = 0
        self._shown_stamp_ns = -1
        self._diagnostics: dict[str, dict[str, Any]] = {}
        self._client_channels: dict[tuple[int, int], tuple[str, str]] = {}
        self._select_limit = RateLimiter(10.0)
        self._warn_limit = RateLimiter(1.0)
        self.refused = 0
        self.forwarded_operator = 0
        self.client_subscribed = threading.Event()

        self.fox_context = foxglove.Context()
        self._io = rclpy.create_node(
            "live_io", namespace=self.get_namespace(), use_global_arguments=False, start_parameter_services=False
        )
        self.in_run = "live" in parameter(self, "graph.roles", list(topics.ROLES))
        if self.hold_for_client_s > 0 and not self.in_run:
            raise ConfigError("live.hold_for_client_s", "needs a run that waits for live (graph.roles with live)")
        self._make_forwarded_channels(ns)
        self._watchers: Counter[str] = Counter()  # contract topic -> client subscriptions that need it
        self._watchers_changed = False
        self.started = False  # every role of the run said graph_ready: new readers cannot upset its barrier
        self.raw_subscriptions: dict[str, Any] = {}
        self._sources: dict[str, RunPublisher] = {}  # topics one node publishes: a stray's are not shown
        if self.in_run:  # a role of the run: every reader from the start, counted by the barrier, tick 0 on
            for name in self._forwarded:
                self._subscribe(name)
        self.signals = foxglove.Channel(
            topics.resolve(ns, SIGNALS),
            schema=signals_schema(self.rig.outputs, self.rig.chambers),
            context=self.fox_context,
        )
        self.diagnostics_channel = foxglove.Channel(
            topics.resolve(ns, DIAGNOSTICS), schema=diagnostics_schema(), context=self.fox_context
        )
        self.server = self._start_server(host, port, self._operator_services(ns))
        self.port = self.server.port
        self._start_timers(rate_hz)
        self.get_logger().info(
            f"Foxglove WebSocket on ws://{host}:{self.port} ({len(self._forwarded)} topics, "
            f"{'a role of the run: subscribed to all' if self.in_run else 'subscribing to what clients watch'})"
        )

    def _server_parameters(self) -> tuple[str, int, float]:
        """(host, port, signals rate in Hz) of the `live.*` parameters, checked; sets `hold_for_client_s`."""
        host = str(parameter(self, "live.host", "127.0.0.1"))
        port = int(parameter(self, "live.port", 8765))
        rate_hz = float(parameter(self, "live.signals_rate_hz", 30.0))
        self.hold_for_client_s = float(parameter(self, "live.hold_for_client_s", 0.0))
        if not 0 <= port <= 65535:
            raise ConfigError("live.port", f"must be 0-65535, got {port}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
            raise ConfigError("live.signals_rate_hz", f"must be in (0, 1000] Hz, got {rate_hz}")
        if not (math.isfinite(self.hold_for_client_s) and 0 <= self.hold_for_client_s <= 3600):
            raise ConfigError("live.hold_for_client_s", f"must be 0-3600 s, got {self.hold_for_client_s}")
        return host, port, rate_hz

    def _make_forwarded_channels(self, ns: str) -> None:
        """One CDR channel per contract topic, and which contract topics each Foxglove channel is made of."""
        self._forwarded: dict[str, tuple[Any, Any, Any]] = {}  # contract topic -> (forwarded, channel, QoS kind)
        self._needs: dict[str, tuple[str, ...]] = {}  # Foxglove channel -> contract topics it is made of
        for forwarded, entry in zip(forwarded_topics(ns), topics.GRAPH, strict=True):
            schema = foxglove.Schema(
                name=forwarded.msg_type, encoding="ros2msg", data=message_definition(forwarded.msg_type).encode()
            )
            channel = foxglove.Channel(forwarded.name, schema=schema, message_encoding="cdr", context=self.fox_context)
            self._forwarded[entry.name] = (forwarded, channel, entry.qos)
            self._needs[forwarded.name] = (entry.name,)
        self._needs[topics.resolve(ns, SIGNALS)] = tuple(self.names)
        self._needs[topics.resolve(ns, DIAGNOSTICS)] = (topics.DIAGNOSTICS,)

    def _operator_services(self, ns: str) -> list[Service]:
        """The operator topics' publishers and the regulator's Trigger clients; the Foxglove services that use them."""
        self.operator_pubs = {
            topic: self.create_publisher(_OPERATOR_TYPES[topic], topics.resolve(ns, topic), qos("stream"))
            for topic in OPERATOR_TOPICS
        }
        self.reset_client: TriggerClient = self.create_client(Trigger, topics.resolve(ns, topics.RESET_SERVICE))
        self.estop_client: TriggerClient = self.create_client(Trigger, topics.resolve(ns, ESTOP_SERVICE))
        self.release_client: TriggerClient = self.create_client(
            Trigger, topics.resolve(ns, topics.RELEASE_STOP_SERVICE)
        )
        return [
            Service(topics.resolve(ns, topics.RESET_SERVICE), schema=_trigger_schema(), handler=self.on_reset),
            Service(topics.resolve(ns, topics.RELEASE_STOP_SERVICE), schema=_trigger_schema(), handler=self.on_release),
            Service(topics.resolve(ns, ESTOP_SERVICE), schema=_trigger_schema(), handler=self.on_estop),
        ]

    def _start_server(self, host: str, port: int, services: list[Service]) -> WebSocketServer:
        """The Foxglove WebSocket server; ConfigError (live.port) where it cannot bind."""
        try:
            return foxglove.start_server(
                name=f"pam-rigs {self.rig.name}",
                host=host,
                port=port,
                context=self.fox_context,
                capabilities=[Capability.ClientPublish, Capability.Services, Capability.Time],
                supported_encodings=["json", "cdr"],
                server_listener=_Listener(self),  # type: ignore[arg-type]  # has the methods our capabilities call
                services=services,
            )
        except Exception as err:  # the sdk raises its own error type for a port in use or a bad host
            raise ConfigError("live.port", f"cannot serve on {host}:{port}: {err}") from None

    def _start_timers(self, rate_hz: float) -> None:
        """Drain and signals timers (cancelled until a reader exists outside a run), the watcher and join timers."""
        self.drain_timer = wall_timer(self, DRAIN_PERIOD_S, self.drain)
        self.signals_timer = wall_timer(self, 1.0 / rate_hz, self.publish_signals)
        if not self.in_run:  # no reader yet: no wake-ups either (each costs the executor about 0.3 ms)
            self.drain_timer.cancel()
            self.signals_timer.cancel()
            self.watch_timer = wall_timer(self, WATCH_PERIOD_S, self._follow_watchers)
        self.barrier: GraphBarrier | None = None
        self._hold_started = time.monotonic()
        self._hold_timer = wall_timer(self, 0.05, self._maybe_join_graph)

    def _maybe_join_graph(self) -> None:
        """Say graph_ready (so the plant may start) once matched; with a hold, once a client watches too."""
        waited = time.monotonic() - self._hold_started
        if self.hold_for_client_s > 0 and not self.client_subscribed.is_set() and waited < self.hold_for_client_s:
            return
        self._hold_timer.cancel()
        self.barrier = GraphBarrier(
            self, "live", self.rig.namespace, lockstep=self.rig.timing.lockstep, on_ready=self._on_graph_started
        )
        for entry in topics.GRAPH:
            if entry.publisher != "*" and entry.name in self.raw_subscriptions:
                self.barrier.watch_subscription(entry.name, self.raw_subscriptions[entry.name])

    def _on_graph_started(self) -> None:
        self.started = True
        self._watchers_changed = True
        for source in self._sources.values():  # every role ready: each topic's one listed publisher is the run's
            source.graph_started()

    def _subscribe(self, name: str) -> None:
        forwarded, _, qos_kind = self._forwarded[name]
        self.raw_subscriptions[name] = self._io.create_subscription(
            message_class(forwarded.msg_type), forwarded.name, lambda _m: None, qos(qos_kind), raw=True
        )
        if topics.spec(name).publisher in topics.SINGLE_NODE_ROLES and name not in self._sources:
            # the view shows the run's own data
            self._sources[name] = RunPublisher(self._io, forwarded.name, name, self.rig.namespace)
            if self.started:  # joined a running graph: its listed node of the role's name is the source
                self._sources[name].graph_started()

    def watch(self, channel_topic: str, change: int) -> None:
        """A client (un)subscribed a Foxglove channel (server thread): count what it needs."""
        with self._lock:
            for name in self._needs.get(channel_topic, ()):
                self._watchers[name] += change
            self._watchers_changed = True

    def _follow_watchers(self) -> None:
        """Outside a run's roles, a topic has a reader only while a client watches a channel made of it,
        and only once the run has started (an extra reader during the start-up barrier could stand in
        for a missing one). Runs on the executor thread, where the readers are drained."""
        if not (self._watchers_changed and self.started):
            return
        with self._lock:
            self._watchers_changed = False
            wanted = {name for name, count in self._watchers.items() if count > 0}
        for name in sorted(wanted - set(self.raw_subscriptions)):
            self._subscribe(name)
        for name in sorted(set(self.raw_subscriptions) - wanted):
            self._io.destroy_subscription(self.raw_subscriptions.pop(name))
        for timer in (self.drain_timer, self.signals_timer):
            if self.raw_subscriptions and timer.is_canceled():
                timer.reset()
            elif not self.raw_subscriptions and not timer.is_canceled():
                timer.cancel()

    def drain(self) -> None:
        """Forward everything the raw subscriptions hold; keep the latest data messages for the signals."""
        for name, sub in self.raw_subscriptions.items():
            forwarded, channel, _ = self._forwarded[name]
            source = self._sources.get(name)
            for data, info in rclpy_private.take_all(sub, raw=True):
                if source is None or source.accepts(info):
                    self._forward(data, channel, forwarded)

    def _forward(self, data: bytes, channel: Any, forwarded: Any) -> None:
        if forwarded.stamped:
            stamp = header_stamp_ns(data)
            self._latest_stamp_ns = max(self._latest_stamp_ns, stamp)
        else:
            stamp = self._latest_stamp_ns if self.lockstep else time.time_ns()
        if channel.has_sinks():
            channel.log(data, log_time=stamp)
        recent = self._recent.get(forwarded.name)
        if recent is not None:  # the last few ticks of each data topic, for the signals
            recent[stamp] = data
            if len(recent) > RECENT_TICKS:
                del recent[min(recent)]
        elif forwarded.name == topics.DIAGNOSTICS:
            self._on_diagnostics(data, stamp)

    def _on_diagnostics(self, data: bytes, stamp: int) -> None:
        """/diagnostics is about one message per node and second: decoded every time."""
        array = deserialize_message(data, message_class(topics.DIAGNOSTIC_ARRAY))
        for status in array.status:
            self._diagnostics[status.name] = diagnostic_values(
                int.from_bytes(status.level, "little") if isinstance(status.level, bytes) else int(status.level),
                status.message,
                ((kv.key, kv.value) for kv in status.values),
            )
        if self.diagnostics_channel.has_sinks():
            self.diagnostics_channel.log(dict(self._diagnostics), log_time=stamp)

    def publish_signals(self) -> None:
        """Decode the latest state and pressures (rate-limited, only while a client watches) into display units."""
        if self._latest_stamp_ns:
            self.server.broadcast_time(self._latest_stamp_ns)
        states = self._recent[self.names[topics.STATE]]
        if not states or max(states) == self._shown_stamp_ns or not self.signals.has_sinks():
            return
        applied, measured = self._recent[self.names[topics.APPLIED]], self._recent[self.names[topics.MEASURED]]
        # the newest tick whose command and measured pressures are in (topics arrive in no fixed order:
        # shown before its pressures, a tick would carry the previous tick's), else the newest
        complete = [k for k in states if k in applied and k in measured]
        stamp = max(complete) if complete else max(states)
        self._shown_stamp_ns = max(states)
        joint_state = message_class(topics.JOINT_STATE)

        def at_stamp(topic: str, msg_type: Any = joint_state) -> Any:
            """The topic's message of this tick; else (realtime: the reference's own clock) the latest before it."""
            recent = self._recent[self.names[topic]]
            earlier = [k for k in recent if k <= stamp]
            raw = recent.get(stamp) if stamp in recent else (recent[max(earlier)] if earlier else None)
            return None if raw is None else deserialize_message(raw, msg_type)

        state = at_stamp(topics.STATE)
        trajectory = at_stamp(topics.REFERENCE, message_class(topics.TRAJECTORY))
        reference = list(trajectory.points[0].positions) if trajectory is not None and trajectory.points else None
        pressures = {t: at_stamp(t) for t in (topics.SETPOINT, topics.APPLIED, topics.MEASURED)}
        efforts = {t: None if m is None else list(m.effort) for t, m in pressures.items()}
        source = pressures[topics.APPLIED].header.frame_id if pressures[topics.APPLIED] is not None else ""
        message = signals_message(
            stamp / 1e9,
            self.rig.outputs,
            list(state.position),
            reference,
            self.rig.chambers,
            efforts[topics.SETPOINT],
            efforts[topics.APPLIED],
            efforts[topics.MEASURED],
            source,
        )
        self.signals.log(message, log_time=stamp)

    # ---- operator actions (called on the server's threads) ----

    def refuse(self, reason: str) -> None:
        """Count and report a refused operator message (reports rate-limited: a flood does not flood the log)."""
        self.refused += 1
        if self._warn_limit.ready():
            self.get_logger().warning(f"refused ({self.refused} so far): {reason}")
            self.server.publish_status(reason, StatusLevel.Warning)

    def on_client_advertise(self, client_id: int, channel: ClientChannel) -> None:
        try:
            topic = operator_topic(self.rig.namespace, channel.topic)
            if channel.encoding not in ("json", "cdr"):
                raise OperatorError(f"{channel.topic}: encoding {channel.encoding!r} (json or cdr)")
            wanted = OPERATOR_TYPES_SHORT[topic]
            if channel.schema_name not in wanted:
                raise OperatorError(f"{channel.topic}: schema {channel.schema_name!r}, expected {wanted[0]}")
        except OperatorError as err:
            self.refuse(str(err))
            return
        with self._lock:
            self._client_channels[(client_id, channel.id)] = (topic, channel.encoding)

    def on_client_unadvertise(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self._client_channels.pop((client_id, channel_id), None)

    def on_message_data(self, client_id: int, channel_id: int, data: bytes) -> None:
        with self._lock:
            known = self._client_channels.get((client_id, channel_id))
        if known is None:
            self.refuse(f"client {client_id}: message on channel {channel_id}, which is not an operator topic")
            return
        topic, encoding = known
        try:
            if encoding == "json":
                value = decode_json_payload(topic, data)
            else:
                try:
                    value = deserialize_message(data, _OPERATOR_TYPES[topic]).data
                except Exception:  # rclpy raises several types for malformed CDR
                    raise OperatorError(f"{topic}: payload is not a CDR {OPERATOR_TOPICS[topic]}") from None
            value = operator_value(topic, value, self.controllers)
            if topic == topics.SELECT_CONTROLLER and not self._select_limit.ready():
                raise OperatorError("select_controller: more than 10 requests per second, dropped")
        except OperatorError as err:
            self.refuse(str(err))
            return
        self.operator_pubs[topic].publish(_OPERATOR_TYPES[topic](data=value))
        self.forwarded_operator += 1
        self.get_logger().info(f"client {client_id}: {topic} <- {value!r}")

    def _call(self, client: TriggerClient, what: str) -> tuple[bool, str]:
        """Call a Trigger service of the rig and wait (on this server thread) for the answer."""
        if not client.service_is_ready():
            return False, f"{client.srv_name} is not available"
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(SERVICE_TIMEOUT_S):
            future.cancel()
            return False, f"{what}: no answer from {client.srv_name} within {SERVICE_TIMEOUT_S:g} s"
        result = future.result()
        return bool(result.success), str(result.message)  # type: ignore[union-attr]  # done, not cancelled

    def on_reset(self, request: ServiceRequest) -> bytes:
        success, message = self._call(self.reset_client, "reset")
        self.get_logger().warning(f"client {request.client_id}: reset -> {success}, {message}")
        return json.dumps({"success": success, "message": message}).encode()

    def on_release(self, request: ServiceRequest) -> bytes:
        success, message = self._call(self.release_client, "release_stop")
        self.get_logger().warning(f"client {request.client_id}: release_stop -> {success}, {message}")
        return json.dumps({"success": success, "message": message}).encode()

    def on_estop(self, request: ServiceRequest) -> bytes:
        if self.estop_client.service_is_ready():
            success, message = self._call(self.estop_client, "emergency stop")
        else:  # no service in this regulator: the topic, and wait until every reader acknowledged it
            publisher = self.operator_pubs[topics.EMERGENCY_STOP]
            readers = publisher.get_subscription_count()
            publisher.publish(Bool(data=True))
            wait_acked([publisher], SERVICE_TIMEOUT_S)
            success = readers > 0
            message = (
                f"published on {publisher.topic_name}, acknowledged by {readers} readers"
                if success
                else f"nobody subscribes to {publisher.topic_name}"
            )
        self.get_logger().error(f"client {request.client_id}: EMERGENCY STOP -> {success}, {message}")
        return json.dumps({"success": success, "message": message}).encode()

    def close(self) -> None:
        self.server.stop()
        self._io.destroy_node()
        self.get_logger().info(
            f"live view closed: {self.forwarded_operator} operator messages forwarded, {self.refused} refused"
        )


# schema names a client may advertise an operator topic with (Foxglove's Publish panel uses the first)
OPERATOR_TYPES_SHORT = {
    topic: (msg_type, msg_type.replace("/msg/", "/")) for topic, msg_type in OPERATOR_TOPICS.items()
}


class _Listener:
    """foxglove-sdk ServerListener: hands client events to the node."""

    def __init__(self, node: LiveNode) -> None:
        self.node = node

    def on_subscribe(self, client: foxglove.websocket.Client, channel: ChannelView) -> None:
        self.node.watch(channel.topic, +1)
        if channel.topic == self.node.names[topics.STATE]:
            self.node.client_subscribed.set()

    def on_unsubscribe(self, client: foxglove.websocket.Client, channel: ChannelView) -> None:
        self.node.watch(channel.topic, -1)

    def on_client_advertise(self, client: foxglove.websocket.Client, channel: ClientChannel) -> None:
        self.node.on_client_advertise(client.id, channel)

    def on_client_unadvertise(self, client: foxglove.websocket.Client, client_channel_id: int) -> None:
        self.node.on_client_unadvertise(client.id, client_channel_id)

    def on_message_data(self, client: foxglove.websocket.Client, client_channel_id: int, data: bytes) -> None:
        self.node.on_message_data(client.id, client_channel_id, data)


NODE_SPEC = NodeSpec(LiveNode, close=lambda n: n.close())


def build_parser() -> argparse.ArgumentParser:
    """pam-live's own options, before `--ros-args` (the docs' reference lists them from here)."""
    parser = argparse.ArgumentParser(prog="pam-live", description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", nargs="?", type=Path, help="rig YAML (else give --params-file in --ros-args)")
    parser.add_argument("--port", type=live_port, help="WebSocket port (default 8765; 0: any free port, logged)")
    parser.add_argument("--host", help="address to bind (default 127.0.0.1; 0.0.0.0 for other computers)")
    parser.add_argument(
        "--hold-for-client",
        type=float,
        metavar="S",
        help="in a run that waits for `live` (pam-run --wait-for live): hold its start until a "
        "client watches the state, at most S seconds",
    )
    return parser


def ros_arguments(argv: list[str]) -> list[str]:
    """`pam-live [rig.yaml] [--port N] [--host H] [--hold-for-client S] [--ros-args ...]` -> ROS arguments."""
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    ros = argv[len(own) + 1 :] if "--ros-args" in argv else []
    parser = build_parser()
    options = parser.parse_args(own)
    extra: list[str] = []
    if options.rig is not None:
        if not options.rig.is_file():
            parser.exit(2, f"pam-live: error: {options.rig}: no such rig file\n")
        from pam_interfaces.rig import read_rig_file

        try:
            namespace = rig_section(read_rig_file(options.rig)).namespace
        except ConfigError as err:
            parser.exit(2, f"pam-live: error: {err}\n")
        extra += ["-r", f"__ns:={namespace}", "--params-file", str(options.rig)]
    for name, value in (
        ("live.port", options.port),
        ("live.host", options.host),
        ("live.hold_for_client_s", options.hold_for_client),
    ):
        if value is not None:
            extra += ["-p", f"{name}:={value}"]
    return ["--ros-args", *extra, *ros]


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    sys.argv = [sys.argv[0], *ros_arguments(args)]
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
