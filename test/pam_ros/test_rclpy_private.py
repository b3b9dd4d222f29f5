"""The private rclpy APIs pam_ros relies on still exist and behave: a new rclpy that changes one
fails here, naming the attribute (`rclpy_private.check`), before a run would."""

from __future__ import annotations

import time
import types

import pytest
from rclpy.exceptions import TimerCancelledError
from std_msgs.msg import Int32

from pam_ros import rclpy_private
from pam_ros.endpoints import wall_timer
from pam_ros.qos import STREAM_QOS


def test_every_private_attribute_is_there() -> None:
    rclpy_private.check()  # raises RclpyPrivateApiError naming the attribute that is gone


def test_check_names_what_is_gone(monkeypatch) -> None:
    monkeypatch.setattr(rclpy_private, "_rclpy", types.SimpleNamespace())
    with pytest.raises(rclpy_private.RclpyPrivateApiError, match=r"rclpy_implementation\.WaitSet is gone"):
        rclpy_private.check()


def test_wait_take_and_timer_calls_work_as_the_data_loop_uses_them(make_node) -> None:
    node = make_node("private_api")
    got: list[int] = []
    with_info = node.create_subscription(Int32, "/t/a", lambda msg, info: got.append(msg.data), STREAM_QOS)
    plain = node.create_subscription(Int32, "/t/b", lambda msg: got.append(msg.data), STREAM_QOS)
    raw = node.create_subscription(Int32, "/t/b", lambda msg: None, STREAM_QOS, raw=True)
    timer = wall_timer(node, 0.01, lambda: None)
    pub_a = node.create_publisher(Int32, "/t/a", STREAM_QOS)
    pub_b = node.create_publisher(Int32, "/t/b", STREAM_QOS)
    deadline = time.monotonic() + 5.0
    while (pub_a.get_subscription_count(), pub_b.get_subscription_count()) != (1, 2):
        assert time.monotonic() < deadline, "publishers never matched"
        time.sleep(0.01)
    assert rclpy_private.wants_message_info(with_info) is True
    assert rclpy_private.wants_message_info(plain) is False
    pub_a.publish(Int32(data=7))
    for k in range(3):
        pub_b.publish(Int32(data=k))
    time.sleep(0.05)  # > the timer's period: it is ready too

    wait_set = rclpy_private.wait_set(node.context, 3, 1)
    subs = [with_info, plain, raw]
    rclpy_private.fill_wait_set(wait_set, subs, [timer])
    wait_set.wait(1_000_000_000)
    ready = rclpy_private.ready_ids(wait_set, "subscription")
    assert ready == {rclpy_private.handle_id(s) for s in subs}
    assert rclpy_private.ready_ids(wait_set, "timer") == {rclpy_private.handle_id(timer)}

    msg, info = rclpy_private.take_message(with_info, False)
    assert msg.data == 7 and len(info["publisher_gid"]["data"]) > 0
    assert rclpy_private.take_message(with_info, False) is None  # empty: None, not an exception
    assert [m.data for m, _ in rclpy_private.take_all(plain, raw=False)] == [0, 1, 2]
    raw_bytes = [data for data, _ in rclpy_private.take_all(raw, raw=True)]
    assert len(raw_bytes) == 3 and all(isinstance(b, bytes) for b in raw_bytes)
    rclpy_private.call_timer(timer)
    timer.cancel()
    with pytest.raises(TimerCancelledError):
        rclpy_private.call_timer(timer)
    with rclpy_private.hold(plain):
        pass


def test_a_serialized_publish_without_the_gil_reaches_a_subscriber(ros_domain: int) -> None:
    """`serialized_publisher` (ctypes, the GIL dropped for the middleware's write) delivers the bytes it is given."""
    import time

    import rclpy
    from sensor_msgs.msg import JointState

    from pam_loop import wire
    from pam_ros.rclpy_private import serialized_publisher

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("serialized_publish", context=context)
        got: list[JointState] = []
        node.create_subscription(JointState, "/pam_test/serialized", got.append, 10)
        publisher = node.create_publisher(JointState, "/pam_test/serialized", 10)
        send = serialized_publisher(publisher)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while not got and time.monotonic() < deadline:
            send(wire.joint_state(1_500_000_000, ["muscle"], [0.06], [0.0], [250e3], "pid"))
            executor.spin_once(timeout_sec=0.05)
        assert got, "nothing arrived"
        msg = got[0]
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1, 500_000_000, "pid")
        assert list(msg.effort) == [250e3]
    finally:
        rclpy.shutdown(context=context)
