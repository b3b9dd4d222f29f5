"""Who may publish a topic one node of the run publishes: its first publisher (`FirstPublisher`).

State, pressure/measured and /clock come from the plant, pressure/applied and
active_controller from the regulator, reference from the reference node: one publisher each.
Any node on the domain can publish there too (no DDS security in these wheels); without a
check, the reference node answered a stray's states with references, a controller ran its
law on a stray state stamped on the tick grid (a setpoint of 0 Pa in the middle of a step),
and the recorder wrote the stray's messages into the run's own topics, which pam-analyze and
pam-run's summary read as the rig's motion. So each reader binds a topic to the endpoint that
sent first, as the regulator binds its clock (`pam_control.senders`), and drops the rest: a
second live publisher is foreign for the rest of the run; a bound publisher that left the
graph (a restarted node) is replaced by the next one. A stray that is first, before the
plant's first tick, is bound instead (then the rig's own messages are dropped, nobody
computes, and the regulator's watchdog makes it safe): this catches a second sender, not a
first one (see README, security).

Cost per message: one dict lookup of the sender's endpoint id; a graph query only per new id.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rclpy.node import Node

from pam_control.senders import SenderBinding


def sender_id(info: Mapping[str, Any] | None) -> bytes:
    """The publisher's endpoint id of a message's info (b"" where the middleware gives none)."""
    gid = (info or {}).get("publisher_gid")
    return bytes(gid["data"]) if gid else b""


class FirstPublisher:
    """The rightful publisher of one topic as seen by one reader (`node`): see the module doc."""

    def __init__(self, node: Node, topic: str, action: str = "its messages are ignored") -> None:
        """`action`: what the reader does with a second publisher's messages (for the log line)."""
        self.node = node
        self.topic = topic
        self.action = action
        self._binding = SenderBinding()
        self._foreign: set[bytes] = set()
        self.dropped = 0  # messages of a second publisher
        self.last_foreign = ""  # the node name of the last publisher judged foreign (for a log line)

    def accepts(self, info: Mapping[str, Any] | None) -> bool:
        """True if the message with this info comes from the topic's rightful publisher."""
        sender = sender_id(info)
        if not sender or self._binding.bound.get(self.topic) == sender:
            return True
        if sender in self._foreign:
            self.dropped += 1
            return False
        publishers = self.publishers()
        other = self._binding.check(self.topic, sender, lambda: publishers)
        if other is None:
            return True
        self._foreign.add(sender)
        self.dropped += 1
        self.last_foreign = publishers.get(sender, "an unnamed node")
        self.node.get_logger().error(
            f"{self.topic}: a second publisher ({self.last_foreign}) besides "
            f"{publishers.get(other, 'the first one')}: {self.action}"
        )
        return False

    def publishers(self) -> dict[bytes, str]:
        """The topic's publishers now: endpoint id -> node name with its namespace."""
        return {
            bytes(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self.node.get_publishers_info_by_topic(self.topic)
        }
