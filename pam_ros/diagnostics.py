"""One DiagnosticStatus of a node on /diagnostics (timeouts, clip counts, compute time)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from pam_interfaces import topics
from pam_ros.qos import STREAM_QOS


class Diagnostics:
    """Publishes one DiagnosticStatus of this node on /diagnostics."""

    def __init__(self, node: Node, name: str) -> None:
        self.node = node
        self.name = name
        self.publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, STREAM_QOS)

    def destroy(self) -> None:
        """Destroy the /diagnostics publisher (node cleanup)."""
        self.node.destroy_publisher(self.publisher)

    def publish(self, stamp: Any, values: Mapping[str, Any], level: int = 0, message: str = "ok") -> None:
        status = DiagnosticStatus(
            level=bytes([level]), name=self.name, message=message, hardware_id=self.node.get_fully_qualified_name()
        )
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = stamp
        self.publisher.publish(array)
