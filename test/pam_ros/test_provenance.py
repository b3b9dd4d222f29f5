"""`RunPublisher` on real rclpy, in-process: the run's node (by its role's name) is a topic's rightful
publisher, a second live one is dropped and counted (also after the first left), a restarted run node
is taken, and before the graph is up another node's messages bind nothing."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Int32

from pam_interfaces import topics
from pam_ros.provenance import RunPublisher, sender_id
from pam_ros.qos import STREAM_QOS

TOPIC = "/state"  # contract topic `state` (the plant's) in the root namespace: run nodes /plant_sim, /plant_daq


class Reader:
    """A subscription on TOPIC that records what it heard and what its RunPublisher let through."""

    def __init__(self, make_node: Callable[..., Any]) -> None:
        self.node = make_node("reader")
        self.source = RunPublisher(self.node, TOPIC, topics.STATE, "/")
        self.heard: list[int] = []
        self.taken: list[int] = []
        self.node.create_subscription(Int32, TOPIC, self.on_message, STREAM_QOS)
        self.executor = SingleThreadedExecutor(context=self.node.context)
        self.executor.add_node(self.node)

    def on_message(self, msg: Int32, info: Any) -> None:
        self.heard.append(msg.data)
        if self.source.accepts(info):
            self.taken.append(msg.data)

    def spin_until(self, done: Callable[[], bool], what: str, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, what
            self.executor.spin_once(timeout_sec=0.02)

    def publisher(self, node: Any) -> Any:
        """A publisher of `node` on TOPIC, matched and listed (with its node's name) in the reader's graph."""
        pub = node.create_publisher(Int32, TOPIC, STREAM_QOS)
        name = f"/{node.get_name()}"
        self.spin_until(
            lambda: pub.get_subscription_count() >= 1 and name in self.source.publishers().values(),
            f"{name} never matched",
        )
        return pub

    def send(self, pub: Any, values: list[int]) -> None:
        want = len(self.heard) + len(values)
        for value in values:
            pub.publish(Int32(data=value))
        self.spin_until(lambda: len(self.heard) >= want, "messages never arrived")


def test_the_run_node_is_taken_a_stray_dropped_a_restarted_run_node_taken(make_node) -> None:
    reader = Reader(make_node)
    try:
        stray = reader.publisher(make_node("stray"))
        plant_node = make_node("plant_sim")
        plant = reader.publisher(plant_node)
        reader.send(stray, [100])  # first, but not the plant's name while the plant is listed: foreign
        reader.send(plant, [1, 2, 3])
        reader.send(stray, [101])
        reader.send(plant, [4])
        assert reader.taken == [1, 2, 3, 4] and reader.source.dropped == 2
        plant_node.destroy_publisher(plant)  # the plant restarts: its endpoint leaves the graph
        reader.spin_until(lambda: "/plant_sim" not in reader.source.publishers().values(), "the plant never left")
        restarted = reader.publisher(make_node("plant_daq"))
        reader.send(stray, [102])  # still foreign: it was second while the plant lived
        reader.send(restarted, [5])
        assert reader.taken == [1, 2, 3, 4, 5] and reader.source.dropped == 3
    finally:
        reader.executor.shutdown()


def test_before_the_graph_is_up_only_the_run_node_binds_then_a_renamed_one_may(make_node) -> None:
    """No node of the plant's name: before `graph_started` a named stranger's messages are dropped and
    bind nothing; after it, the first sender binds (a plant renamed by a launch file) and keeps it."""
    reader = Reader(make_node)
    try:
        early = reader.publisher(make_node("early_stray"))
        reader.send(early, [100, 101])
        assert reader.taken == [] and reader.source.bound is None and reader.source.dropped == 2
        renamed = reader.publisher(make_node("my_plant"))
        reader.source.graph_started()  # every role said graph_ready; no /plant_sim or /plant_daq listed
        assert reader.source.bound is None
        reader.send(renamed, [1, 2])
        reader.send(early, [102])
        assert reader.taken == [1, 2] and reader.source.dropped == 3
    finally:
        reader.executor.shutdown()


def test_a_message_without_a_sender_id_is_not_judged() -> None:
    """A middleware that gives no publisher id: nothing to check against (as the regulator's checks)."""
    assert sender_id(None) == b"" == sender_id({})
    assert sender_id({"publisher_gid": {"data": [1, 2, 3]}}) == b"\x01\x02\x03"


@pytest.mark.slow
def test_a_run_node_second_while_the_bound_one_lingers_is_taken_once_that_one_left(make_node) -> None:
    """A plant restarted at once is second while its old endpoint is still listed (about 3 s after a
    SIGKILL): foreign then, taken once the old one left (judged again at most once a second; a sender
    foreign for good would lose every message of the restarted plant)."""
    from pam_ros.provenance import RECHECK_PERIOD_S

    reader = Reader(make_node)
    try:
        old_node = make_node("plant_sim")
        old = reader.publisher(old_node)
        reader.send(old, [1])
        restarted = reader.publisher(make_node("plant_daq"))
        reader.send(restarted, [100])  # the old endpoint lingers: second
        assert reader.taken == [1] and reader.source.dropped == 1
        old_node.destroy_publisher(old)
        reader.spin_until(lambda: "/plant_sim" not in reader.source.publishers().values(), "the old one never left")
        time.sleep(RECHECK_PERIOD_S)
        reader.send(restarted, [2, 3])
        assert reader.taken == [1, 2, 3] and reader.source.dropped == 1
    finally:
        reader.executor.shutdown()
