"""What every pam-rigs node shares on the ROS side: QoS, parameters, start-up barrier, main().

The only module of pam_interfaces that imports rclpy; nodes stay thin by using it.
"""

from __future__ import annotations

import faulthandler
import gc
import signal
import sys
import threading
import time
import weakref
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import MessageInfo, Subscription
from rclpy.timer import Timer
from rclpy.type_support import MsgT
from std_msgs.msg import String

from pam_interfaces import topics
from pam_interfaces.config import ConfigError, unflatten
from pam_interfaces.data_loop import DataCallbackGroup, ServiceExecutor, serve_data

SHUTDOWN_REPORT_S = 8.0  # pam-run escalates to SIGKILL after 10 s
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# latched state topics hold ONE value (the current one): a late subscriber gets it, not a history
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# readers of latched topics keep more: one value from each of several writers (graph_ready: every node)
LATCHED_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos(kind: str, *, reader: bool = False) -> QoSProfile:
    """The QoS profile of a topic kind of the contract ("stream" or "latched"), for a writer or a reader."""
    if kind == "latched":
        return LATCHED_READER_QOS if reader else LATCHED_QOS
    return STREAM_QOS


def node_parameters(node: Node) -> dict[str, Any]:
    """All parameters of `node` (declared from overrides) as a nested mapping."""
    flat = {name: p.value for name, p in node._parameters.items() if name != "use_sim_time"}
    return unflatten(flat)


def node_kwargs() -> dict[str, Any]:
    """Node options that make the whole rig YAML (`/**` wildcard) visible as parameters."""
    return {"automatically_declare_parameters_from_overrides": True, "allow_undeclared_parameters": True}


def parameter(node: Node, name: str, default: Any) -> Any:
    """A run-level parameter (e.g. `graph.roles`), falling back to `default`."""
    if node.has_parameter(name):
        return node.get_parameter(name).value
    node.declare_parameter(name, default)
    return default


_DATA_GROUPS: weakref.WeakKeyDictionary[Node, DataCallbackGroup] = weakref.WeakKeyDictionary()


def data_subscription(node: Node, msg_type: type[MsgT], topic: str,
                      callback: Callable[[MsgT], None] | Callable[[MsgT, MessageInfo], None]) -> Subscription[MsgT]:
    """A stream subscription of the graph's data (state, pressures, reference, setpoints).

    It is served by the lean data loop of `run_node` (see `pam_interfaces.data_loop`).
    """
    return node.create_subscription(msg_type, topic, callback, STREAM_QOS, callback_group=_data_group(node))


def _data_group(node: Node) -> DataCallbackGroup:
    """The node's one DataCallbackGroup (created on first use)."""
    return _DATA_GROUPS.setdefault(node, DataCallbackGroup())


def wall_timer(node: Node, period_s: float, callback: Callable[[], None], *, data: bool = False) -> Timer:
    """A timer on the steady clock: it fires even before /clock starts (use_sim_time nodes).

    `data=True`: a timer that paces the loop (realtime tick, watchdog), served with the data
    topics by the lean loop of `run_node`."""
    return node.create_timer(period_s, callback, callback_group=_data_group(node) if data else None,
                             clock=Clock(clock_type=ClockType.STEADY_TIME))


class GraphBarrier:
    """Start-up barrier: a node is ready once every edge of the contract it owns is matched.

    Messages published before a reliable reader is matched are lost; in lockstep the
    plant holds the first tick until every role of the run has said `graph_ready`.
    """

    def __init__(self, node: Node, role: str, namespace: str, *,
                 before_announce: Callable[[], None] | None = None,
                 on_ready: Callable[[], None] | None = None) -> None:
        self.node = node
        self._before_announce = before_announce
        self._on_ready = on_ready
        self.role = role
        self.roles = tuple(parameter(node, "graph.roles", list(topics.ROLES)))
        self.namespace = namespace
        self.publishers: dict[str, Publisher[Any]] = {}
        self.subscriptions: dict[str, Subscription[Any]] = {}
        self.ready: Counter[str] = Counter()  # role -> how many nodes of it said ready
        self.announced = False
        self._last_report = time.monotonic()
        self._ready_pub = node.create_publisher(String, topics.resolve(namespace, topics.GRAPH_READY), LATCHED_QOS)
        self._ready_sub = node.create_subscription(
            String, topics.resolve(namespace, topics.GRAPH_READY), self._on_ready_msg, LATCHED_READER_QOS)
        self._timer = wall_timer(node, 0.02, self._poll)

    def watch_publisher(self, topic: str, publisher: Publisher[Any]) -> None:
        self.publishers[topic] = publisher

    def watch_subscription(self, topic: str, subscription: Subscription[Any]) -> None:
        self.subscriptions[topic] = subscription

    def _on_ready_msg(self, msg: String) -> None:
        self.ready[msg.data] += 1

    def _poll(self) -> None:
        if self.poll():
            self._timer.cancel()
            if self._on_ready is not None:
                self._on_ready()

    def missing(self) -> list[str]:
        """The watched endpoints that do not yet see as many peers as the running roles imply."""
        gaps = []
        for topic, pub in self.publishers.items():
            want = topics.expected_subscribers(topic, self.roles)
            if (have := pub.get_subscription_count()) < want:
                gaps.append(f"{topic}: {have}/{want} subscribers")
        for topic, sub in self.subscriptions.items():
            want = topics.expected_publishers(topic, self.roles)
            if (have := sub.get_publisher_count()) < want:
                gaps.append(f"{topic}: {have}/{want} publishers")
        return gaps

    def matched(self) -> bool:
        """True when each watched endpoint sees as many peers as the running roles imply."""
        return not self.missing()

    def poll(self) -> bool:
        """Announce readiness once matched; True when every role of the run is ready."""
        if not self.announced and self.matched():
            if self._before_announce is not None:
                self._before_announce()
            self._ready_pub.publish(String(data=self.role))
            self.announced = True
        waiting = self.waiting()
        done = self.announced and not waiting
        if not done and time.monotonic() - self._last_report > 5.0:
            self._last_report = time.monotonic()
            self.node.get_logger().warning(
                f"still connecting: missing {self.missing() or 'nothing'}; waiting for roles {waiting}")
        return done


    def waiting(self) -> list[str]:
        """Roles of the run (one entry per node) that have not said ready yet."""
        wanted = Counter(self.roles)
        heard = Counter(self.ready)
        if self.announced:  # our own announcement may not have looped back yet
            heard[self.role] = max(heard[self.role], 1)
        return sorted((wanted - heard).elements())


class Diagnostics:
    """Publishes one DiagnosticStatus of this node on /diagnostics."""

    def __init__(self, node: Node, name: str) -> None:
        self.node = node
        self.name = name
        self.publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, STREAM_QOS)

    def publish(self, stamp: Time, values: Mapping[str, Any], level: int = 0, message: str = "ok") -> None:
        status = DiagnosticStatus(level=bytes([level]), name=self.name, message=message,
                                  hardware_id=self.node.get_fully_qualified_name())
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = stamp
        self.publisher.publish(array)


NodeT = TypeVar("NodeT", bound=Node)


@dataclass(frozen=True)
class NodeSpec(Generic[NodeT]):
    """One node of a process: how to build it, when it is done, how to flush it on the way out."""

    make: Callable[[], NodeT]
    finished: Callable[[NodeT], bool] | None = None
    close: Callable[[NodeT], None] | None = None


def run_node(make_node: Callable[[], NodeT], *, finished: Callable[[NodeT], bool] | None = None,
             close: Callable[[NodeT], None] | None = None) -> int:
    """Own init, spin and shutdown of one node; SIGINT/SIGTERM end it cleanly (see `run_nodes`)."""
    return run_nodes([NodeSpec(make_node, finished, close)])


def run_nodes(specs: list[NodeSpec[Any]]) -> int:
    """Run several nodes in this process on one spinner; SIGINT/SIGTERM end them cleanly.

    Spinning is in threads (lowest latency measured here): by default the data topics on
    their own wait loop and the rest on a SingleThreadedExecutor (`pam_interfaces.data_loop`);
    the parameter `executor: single_threaded` puts everything on the standard executor. The
    main thread waits for a signal or for any node's `finished`, then runs each `close`
    (flush, acks) in order and exits. A configuration error is one line on stderr, exit 2.
    """
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    data_stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    nodes: list[Node] = []
    code = 0
    try:
        try:
            for spec in specs:
                nodes.append(spec.make())
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        gc.collect()
        gc.freeze()  # start-up objects out of the collector's way: shorter GC pauses in the loop
        split = str(parameter(nodes[0], "executor", "split")) != "single_threaded"
        lock = threading.Lock()
        executor = ServiceExecutor(lock) if split else SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        errors: list[BaseException] = []
        threads = [threading.Thread(target=_spin, args=(executor.spin, stop, errors), daemon=True)]
        if split:
            threads.append(threading.Thread(target=_spin, args=(lambda: serve_data(nodes, lock, data_stop), stop,
                                                                errors), daemon=True))
        for thread in threads:
            thread.start()
        while not stop.wait(0.05):
            if any(s.finished is not None and s.finished(n) for s, n in zip(specs, nodes, strict=True)):
                break
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S)  # a hang in shutdown shows its stacks in the log
        data_stop.set()
        executor.shutdown(timeout_sec=2.0)
        for thread in threads:
            thread.join(timeout=2.0)
        code = 1 if errors else 0
        for spec, node in zip(specs, nodes, strict=True):
            if spec.close is not None:
                spec.close(node)
            code = code or int(getattr(node, "exit_code", 0))
    finally:
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code


def _spin(spin: Callable[[], None], stop: threading.Event, errors: list[BaseException]) -> None:
    try:
        spin()
    except ExternalShutdownException:
        pass
    except Exception as err:  # a callback raised: report it, let main() shut down
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        errors.append(err)
        stop.set()


def wait_acked(publishers: list[Publisher[Any]], timeout_s: float = 2.0) -> None:
    """Wait until reliable subscribers acknowledged everything (so the recorder has it)."""
    deadline = time.monotonic() + timeout_s
    for pub in publishers:
        remaining = max(deadline - time.monotonic(), 0.0)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=remaining))
