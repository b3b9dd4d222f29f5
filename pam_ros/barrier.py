"""Start-up barrier: a node announces `graph_ready` once every edge of the contract it owns is matched.

Messages published before a reliable reader is matched are lost; in lockstep the plant
holds the first tick until every role of the run has said `graph_ready`. `wait_acked` is
the other end: on the way out, wait until the readers have everything.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Collection
from typing import TYPE_CHECKING, Any

import rclpy.duration
from rclpy.node import Node
from std_msgs.msg import String

from pam_interfaces import topics
from pam_ros.endpoints import wall_timer
from pam_ros.params import parameter
from pam_ros.qos import LATCHED_QOS, LATCHED_READER_QOS

if TYPE_CHECKING:
    from pam_ros.endpoints import Endpoints

REPORT_PERIOD_S = 5.0  # wall; how often a barrier still waiting says what it misses
POLL_PERIOD_S = 0.02  # wall; how often the barrier looks at its endpoints' match counts


class GraphBarrier:
    """Start-up barrier: a node is ready once every edge of the contract it owns is matched.

    Peers wanted per endpoint come from the contract (`topics.expected_subscribers` /
    `expected_publishers`) for the roles of the run (parameter `graph.roles`, one entry per
    node) in the run's timing mode (`lockstep`: in realtime the regulator reads no `state`).
    Once matched, the node publishes its role on `graph_ready` (latched); the barrier opens
    (`poll()` True, `on_ready` called once) when every role of the run did.
    """

    def __init__(
        self,
        node: Node,
        role: str,
        namespace: str,
        *,
        lockstep: bool,
        before_announce: Callable[[], None] | None = None,
        on_ready: Callable[[], None] | None = None,
        direct: Collection[str] = (),
    ) -> None:
        """`lockstep`: the run's timing mode (`rig.timing.lockstep`), which decides who reads what
        (`topics.TopicSpec.readers`). `direct`: roles of this process that exchange their topics with
        this node by direct calls (the fused rig side, `pam_sim.rig_side_node`): those edges have no
        DDS endpoint to match."""
        self.node = node
        self.lockstep = lockstep
        self.direct = tuple(direct)
        self._before_announce = before_announce
        self._on_ready = on_ready
        self.role = role
        self.roles = tuple(parameter(node, "graph.roles", list(topics.ROLES)))
        self.namespace = namespace
        self.publishers: dict[str, Any] = {}
        self.subscriptions: dict[str, Any] = {}
        self.ready: Counter[str] = Counter()  # role -> how many nodes of it said ready
        self.announced = False
        self._last_report = time.monotonic()
        self._ready_pub = node.create_publisher(String, topics.resolve(namespace, topics.GRAPH_READY), LATCHED_QOS)
        self._ready_sub = node.create_subscription(
            String, topics.resolve(namespace, topics.GRAPH_READY), self._on_ready_msg, LATCHED_READER_QOS
        )
        self._timer = wall_timer(node, POLL_PERIOD_S, self._poll)

    def watch(self, endpoints: Endpoints) -> None:
        """Watch every publisher and subscription of a role's `Endpoints` (see `pam_ros.endpoints`)."""
        for topic, pub in endpoints.publishers.items():
            self.watch_publisher(topic, pub)
        for topic, sub in endpoints.subscriptions.items():
            self.watch_subscription(topic, sub)

    def watch_publisher(self, topic: str, publisher: Any) -> None:
        """Wait until `publisher` of contract topic `topic` sees as many readers as the run implies."""
        self.publishers[topic] = publisher

    def watch_subscription(self, topic: str, subscription: Any) -> None:
        """Wait until `subscription` of contract topic `topic` sees as many writers as the run implies."""
        self.subscriptions[topic] = subscription

    def destroy(self) -> None:
        """Destroy the barrier's graph_ready publisher, subscription and poll timer (node cleanup)."""
        self.node.destroy_timer(self._timer)
        self.node.destroy_subscription(self._ready_sub)
        self.node.destroy_publisher(self._ready_pub)
        self.publishers.clear()
        self.subscriptions.clear()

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
            readers = topics.spec(topic).readers(self.lockstep)
            want = topics.expected_subscribers(topic, self.roles, lockstep=self.lockstep) - self._direct_peers(readers)
            if (have := pub.get_subscription_count()) < want:
                gaps.append(f"{topic}: {have}/{want} subscribers")
        for topic, sub in self.subscriptions.items():
            want = topics.expected_publishers(topic, self.roles) - self._direct_peers((topics.spec(topic).publisher,))
            if (have := sub.get_publisher_count()) < want:
                gaps.append(f"{topic}: {have}/{want} publishers")
        return gaps

    def _direct_peers(self, roles: tuple[str, ...]) -> int:
        return sum(role in roles for role in self.direct)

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
        if not done and time.monotonic() - self._last_report > REPORT_PERIOD_S:
            self._last_report = time.monotonic()
            self.node.get_logger().warning(self.status())
        return done

    def status(self) -> str:
        """What the barrier still waits for, in one line (the log line of a barrier that does not open)."""
        return f"still connecting: missing {self.missing() or 'nothing'}; waiting for roles {self.waiting()}"

    def waiting(self) -> list[str]:
        """Roles of the run (one entry per node) that have not said ready yet."""
        wanted = Counter(self.roles)
        heard = Counter(self.ready)
        if self.announced:  # our own announcement may not have looped back yet
            heard[self.role] = max(heard[self.role], 1)
        return sorted((wanted - heard).elements())


def wait_acked(publishers: list[Any], timeout_s: float = 2.0) -> None:
    """Wait until reliable subscribers acknowledged everything (so the recorder has it)."""
    deadline = time.monotonic() + timeout_s
    for pub in publishers:
        remaining = max(deadline - time.monotonic(), 0.0)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=remaining))
