"""One DiagnosticStatus of a node on /diagnostics (timeouts, clip counts, compute time)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from pam_interfaces import topics
from pam_ros.qos import STREAM_QOS


def percentiles(samples: np.ndarray, *percents: float) -> list[float]:
    """The given percentiles (0-100) of finite `samples`, by linear interpolation (`np.percentile`'s default).

    Not `np.percentile` or `np.median`: their first call imports `numpy.ma` (7-15 ms here), and the
    first 1 Hz report of a node falls inside its control loop: in the regulator that stalls the
    setpoints of one second's report for 15-27 ms at 500 Hz (measured: the worst report's p99 latency
    15 ms against 0.7-1.3 ms in the others)."""
    ordered = np.sort(np.asarray(samples, dtype=float).ravel())
    if ordered.size == 0:
        raise ValueError("percentiles of no samples")
    values = []
    for percent in percents:
        if not 0.0 <= percent <= 100.0:
            raise ValueError(f"percentile {percent} outside 0-100")
        position = (ordered.size - 1) * percent / 100.0
        below = math.floor(position)
        above = min(below + 1, ordered.size - 1)
        values.append(float(ordered[below] + (ordered[above] - ordered[below]) * (position - below)))
    return values


def latency_summary(samples_ms: Sequence[float]) -> dict[str, str]:
    """p50 / p99 / max of sensor-to-command latencies [ms] as /diagnostics carry them ({} for none)."""
    if not len(samples_ms):
        return {}
    samples = np.asarray(samples_ms, dtype=float)
    p50, p99 = percentiles(samples, 50, 99)
    return {
        "latency_ms_p50": f"{p50:.3f}",
        "latency_ms_p99": f"{p99:.3f}",
        "latency_ms_max": f"{samples.max():.3f}",
        "latency_samples": str(len(samples)),
    }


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
