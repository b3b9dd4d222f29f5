"""Who may publish a topic one node of the run publishes (`RunPublisher`).

State, pressure/measured and /clock come from the plant, pressure/applied and
active_controller from the regulator, reference from the reference node: one publisher each
(`topics.SINGLE_NODE_ROLES`). Any node on the domain can publish there too (no DDS security in
these wheels); without a check, the reference node would answer a stray's states with
references, a controller would run its law on a stray state stamped on the tick grid (a setpoint
of 0 Pa in the middle of a step), and the recorder would write the stray's messages into the
run's own topics, which pam-analyze and pam-run's summary read as the rig's motion.

So each reader binds a topic to one sender (its DDS endpoint id) and drops the rest:
- the run's node: a listed publisher whose node has the role's name in the rig namespace
  (`topics.NODE_NAMES`, e.g. /pam/plant_sim), bound when the run's graph is up
  (`graph_started`, every role said graph_ready) or by its first message;
- else, once the graph is up, the first sender, if no publisher of the role's name is listed
  (a node renamed by a launch file; a middleware without node names); before that, such a
  sender's messages are dropped if its node has another name (a renamed plant's tick 0 may be:
  the plant's lockstep timeout then holds and goes on) and taken, unbound, while its node has
  none yet (just discovered: the reference node's tick-0 reference comes before its name);
- a second live publisher is foreign while the bound one is in the graph; once that one left,
  only a node of the role's name takes over (a restarted plant; a known foreign one is judged
  again at most once a second: so a plant restarted at once, second while its old endpoint
  lingered, is taken back); a stray sending on after the plant ended its run is not.
A stray that takes the run node's name, or that sends first where no node of that name is
listed, is bound instead (then the rig's own messages are dropped, nobody computes, and the
regulator's watchdog makes it safe): this tells a second sender apart, it authenticates nobody
(see docs/explanation/safety.md).

Cost per message: one dict lookup of the sender's endpoint id; a graph query only per new id.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from rclpy.node import Node

from pam_interfaces import topics

NOT_YET_NAMED = "a node not yet named"
RECHECK_PERIOD_S = 1.0  # how often a foreign sender is judged again once the bound publisher may have left


def sender_id(info: Mapping[str, Any] | None) -> bytes:
    """The publisher's endpoint id of a message's info (b"" where the middleware gives none)."""
    gid = (info or {}).get("publisher_gid")
    return bytes(gid["data"]) if gid else b""


class RunPublisher:
    """The rightful publisher of one topic as seen by one reader (`node`): see the module doc.

    `topic` is the resolved name, `contract_topic` its `topics.GRAPH` name (whose publisher role
    names the node expected), `namespace` the rig's."""

    def __init__(
        self, node: Node, topic: str, contract_topic: str, namespace: str, action: str = "its messages are ignored"
    ) -> None:
        """`action`: what the reader does with a second publisher's messages (for the log line)."""
        self.node = node
        self.topic = topic
        self.action = action
        role = topics.spec(contract_topic).publisher
        self.expected = frozenset(f"{namespace.rstrip('/')}/{name}" for name in topics.NODE_NAMES[role])
        self.bound: bytes | None = None
        self.open = False  # the run's graph is up (`graph_started`)
        self._foreign: set[bytes] = set()
        self._recheck_at = 0.0  # monotonic s: when a foreign sender may be judged again (the bound one left?)
        self.dropped = 0  # messages of a second publisher

    def graph_started(self) -> None:
        """The run's graph is up (every role said graph_ready, before the plant's first tick): bind the
        one listed publisher of the role's name; from now on a first sender may be bound where none of
        that name is listed. Until then such a sender's messages are dropped: a stray sending before
        the start could otherwise be bound before the plant's node even existed (a reader's barrier
        counts the stray as the publisher it waits for)."""
        self.open = True
        if self.bound is not None:
            return
        named = [gid for gid, name in self.publishers().items() if name in self.expected]
        if len(named) == 1:
            self.bound = named[0]

    def accepts(self, info: Mapping[str, Any] | None) -> bool:
        """True if the message with this info comes from the topic's rightful publisher."""
        sender = sender_id(info)
        if not sender or sender == self.bound:
            return True
        publishers = self._recheck_foreign(sender) if sender in self._foreign else self.publishers()
        if publishers is None:
            self.dropped += 1
            return False
        if self.bound is None:
            return self._judge_unbound(sender, publishers)
        if self.bound not in publishers:
            return self._take_over(sender, publishers)
        return self._reject_second(sender, publishers, self.bound)

    def _recheck_foreign(self, sender: bytes) -> dict[bytes, str] | None:
        """The graph's publishers if a known foreign `sender` may now be judged again, else None (dropped).

        At most once a second, and only if the bound one left and the sender's node has the role's
        name: a node restarted at once (SIGKILL, then up again) is second while its old endpoint
        lingers in the graph (about 3 s), and is taken back once that endpoint is gone.
        """
        now = time.monotonic()
        if now < self._recheck_at:
            return None
        self._recheck_at = now + RECHECK_PERIOD_S
        publishers = self.publishers()
        if self.bound in publishers or publishers.get(sender) not in self.expected:
            return None
        self._foreign.discard(sender)
        return publishers

    def _take_over(self, sender: bytes, publishers: dict[bytes, str]) -> bool:
        """The bound publisher left the graph: only a node of the role's name takes over (a restarted
        plant); a stray still sending after the plant ended its run is foreign (else the recorder would
        write its states into the run's topics)."""
        if publishers.get(sender) in self.expected:
            self.bound = sender
            return True
        self._foreign.add(sender)
        self.dropped += 1
        return False

    def _judge_unbound(self, sender: bytes, publishers: dict[bytes, str]) -> bool:
        """No publisher bound yet: bind a sender of the role's name, or the first one once the graph is up
        where none of that name is listed."""
        named = [gid for gid, name in publishers.items() if name in self.expected]
        if sender in named or (not named and self.open):
            self.bound = sender
            return True
        if named:
            return self._reject_second(sender, publishers, named[0])
        # before the start, no node of the role's name listed: not bound
        if publishers.get(sender, NOT_YET_NAMED) == NOT_YET_NAMED:
            # its node not named yet (just discovered: the reference node's tick-0 reference
            # comes so), taken, judged again with its next message
            return True
        self.dropped += 1  # another node's: dropped, judged again next time
        return False

    def _reject_second(self, sender: bytes, publishers: dict[bytes, str], other: bytes) -> bool:
        """A second publisher besides `other`: foreign from now on, its message dropped, one log line."""
        self._foreign.add(sender)
        self.dropped += 1
        self.node.get_logger().error(
            f"{self.topic}: a second publisher ({publishers.get(sender, 'an unnamed node')}) besides "
            f"{publishers.get(other, 'the first one')}: {self.action}"
        )
        return False

    def publishers(self) -> dict[bytes, str]:
        """The topic's publishers now: endpoint id -> node name with its namespace."""
        return {
            bytes(i.endpoint_gid): (
                NOT_YET_NAMED if topics.UNKNOWN_NODE in i.node_name else f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            )
            for i in self.node.get_publishers_info_by_topic(self.topic)
        }
