"""The `executor` choice of `run_nodes`: parameter, then `$PAM_EXECUTOR`, then `split`; a bad value
names the key; rclpy's EventsExecutor serves data subscriptions and pacing timers; the topics
whose callbacks take message info (which it cannot deliver) are found. Real rclpy, in-process."""

from __future__ import annotations

import os
import threading
import time

import pytest
from std_msgs.msg import Int32

from pam_interfaces.config import ConfigError
from pam_ros.endpoints import data_subscription, wall_timer
from pam_ros.qos import STREAM_QOS
from pam_ros.runner import (
    EXECUTOR_ENV,
    EXECUTORS,
    executor_choice,
    make_executor,
    message_info_topics,
    start_spinning,
)

FLOOD_MESSAGES = 100_000
FLOOD_GROWTH_LIMIT_BYTES = 5_000_000  # split: < 1 MB measured; EventsExecutor ~130 B per message it lags behind


def test_the_parameter_wins_then_the_environment_then_split(make_node, monkeypatch) -> None:
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_choice(make_node("plain")) == "split" == EXECUTORS[0]
    monkeypatch.setenv(EXECUTOR_ENV, "events")
    assert executor_choice(make_node("from_env")) == "events"
    assert executor_choice(make_node("from_param", executor="single_threaded")) == "single_threaded"


def test_a_bad_choice_names_the_key_and_the_choices(make_node, monkeypatch) -> None:
    monkeypatch.setenv(EXECUTOR_ENV, "fast")
    expected = r"'\$PAM_EXECUTOR': 'fast' is not one of split, events, single_threaded"
    with pytest.raises(ConfigError, match=expected):
        executor_choice(make_node("bad"))
    with pytest.raises(ConfigError, match=expected):  # a bad environment is refused, not shadowed by the parameter
        executor_choice(make_node("bad_env", executor="split"))
    monkeypatch.delenv(EXECUTOR_ENV)
    with pytest.raises(ConfigError, match=r"'executor': 'Events' is not one of split, events, single_threaded"):
        executor_choice(make_node("bad_param", executor="Events"))


def test_message_info_callbacks_are_the_ones_listed(make_node) -> None:
    node = make_node("regulator")
    data_subscription(node, Int32, "/t/plain", lambda msg: None)
    data_subscription(node, Int32, "/t/with_info", lambda msg, info: None)
    assert message_info_topics([node]) == ["/t/with_info"]


def test_events_executor_serves_data_subscriptions_and_pacing_timers(make_node, ros_context) -> None:
    node, sender = make_node("controller"), make_node("sender")
    got: list[int] = []
    ticks: list[float] = []
    data_subscription(node, Int32, "/t/state", lambda msg: got.append(msg.data))
    wall_timer(node, 0.01, lambda: ticks.append(time.monotonic()), data=True)
    pub = sender.create_publisher(Int32, "/t/state", STREAM_QOS)
    executor = make_executor("events", threading.Lock(), context=ros_context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:  # as run_nodes spins it
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        for i in range(100):
            pub.publish(Int32(data=i))
        while (len(got) < 100 or len(ticks) < 5) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        executor.wake()
        thread.join(timeout=2.0)
        executor.shutdown(timeout_sec=2.0)
    assert not thread.is_alive()
    assert got == list(range(100))  # every message, in order
    assert len(ticks) >= 5  # the 10 ms data timer ran on it too


def _rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
def test_the_default_executor_keeps_memory_bounded_under_a_stray_flood(make_node, ros_context, monkeypatch) -> None:
    """A stray node floods a data topic faster than the node's callback (1 ms) can serve it. The
    subscription's history (QoS depth) bounds what DDS keeps; rclpy's EventsExecutor queues one
    event per arrival on top, without bound (measured: ~1.3 MB/s at 10 kHz, flat under `split`)."""
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    node, stray = make_node("controller"), make_node("stray")
    kind = executor_choice(node)
    served: list[int] = []
    data_subscription(node, Int32, "/t/reference", lambda msg: (served.append(msg.data), time.sleep(0.001)))
    pub = stray.create_publisher(Int32, "/t/reference", STREAM_QOS)
    stop = threading.Event()
    executor, threads = start_spinning(kind, [node], stop, context=ros_context, poll_s=0.05)
    try:
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        for i in range(2000):  # warm-up: DDS buffers, allocator pools
            pub.publish(Int32(data=i))
        time.sleep(0.5)
        before = _rss_bytes()
        sent = 0
        while sent < FLOOD_MESSAGES:
            pub.publish(Int32(data=sent))
            sent += 1
        grown = _rss_bytes() - before
    finally:
        stop.set()
        executor.wake()
        for thread in threads:
            thread.join(timeout=2.0)
        executor.shutdown(timeout_sec=2.0)
    assert len(served) < FLOOD_MESSAGES / 2  # the flood outran the node (else the test shows nothing)
    assert grown < FLOOD_GROWTH_LIMIT_BYTES, f"{kind}: RSS grew {grown / 1e6:.1f} MB during {sent} stray messages"
