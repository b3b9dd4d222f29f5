"""The QoS profile of each topic kind of the contract (`topics.TopicSpec.qos`)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# latched state topics hold ONE value (the current one): a late subscriber gets it, not a history
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# readers of latched topics keep more: one value from each of several writers (graph_ready: every node)
LATCHED_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def qos(kind: str, *, reader: bool = False) -> QoSProfile:
    """The QoS profile of a topic kind of the contract ("stream" or "latched"), for a writer or a reader."""
    if kind == "latched":
        return LATCHED_READER_QOS if reader else LATCHED_QOS
    return STREAM_QOS
