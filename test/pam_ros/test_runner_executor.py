"""The `executor` choice of `run_nodes`: parameter, then `$PAM_EXECUTOR`, then `events`; a bad value
names the key; rclpy's EventsExecutor serves data subscriptions and pacing timers; the topics
whose callbacks take message info (which it cannot deliver) are found. Real rclpy, in-process."""

from __future__ import annotations

import threading
import time

import pytest
from std_msgs.msg import Int32

from pam_interfaces.config import ConfigError
from pam_ros.endpoints import data_subscription, wall_timer
from pam_ros.qos import STREAM_QOS
from pam_ros.runner import EXECUTOR_ENV, EXECUTORS, executor_choice, make_executor, message_info_topics


def test_the_parameter_wins_then_the_environment_then_events(make_node, monkeypatch) -> None:
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_choice(make_node("plain")) == "events" == EXECUTORS[0]
    monkeypatch.setenv(EXECUTOR_ENV, "split")
    assert executor_choice(make_node("from_env")) == "split"
    assert executor_choice(make_node("from_param", executor="single_threaded")) == "single_threaded"


def test_a_bad_choice_names_the_key_and_the_choices(make_node, monkeypatch) -> None:
    monkeypatch.setenv(EXECUTOR_ENV, "fast")
    expected = r"'\$PAM_EXECUTOR': 'fast' is not one of events, split, single_threaded"
    with pytest.raises(ConfigError, match=expected):
        executor_choice(make_node("bad"))
    with pytest.raises(ConfigError, match=expected):  # a bad environment is refused, not shadowed by the parameter
        executor_choice(make_node("bad_env", executor="split"))
    monkeypatch.delenv(EXECUTOR_ENV)
    with pytest.raises(ConfigError, match=r"'executor': 'Events' is not one of events, split, single_threaded"):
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
