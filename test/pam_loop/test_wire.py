"""The loop's hand-packed CDR bytes read back (rclpy's deserializer) as the message the graph's nodes build.

Not compared byte for byte with `serialize_message`: its alignment padding is whatever the buffer held,
and its buffer has trailing bytes past the message; readers skip both."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pam_interfaces import messages
from pam_loop import wire

STAMPS = [0, 1, 999_999_999, 1_798_176_841_504_559_561]  # zero, sub-second, an epoch time
NAMES = [[], ["muscle"], ["contraction"], ["anterior", "posterior"], ["a", "bb", "ccc"]]


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("names", NAMES)
def test_joint_states_and_pressures_pack_as_rclpy_serializes_them(t_ns: int, names: list[str]) -> None:
    rng = np.random.default_rng(len(names) + t_ns % 97)
    values = rng.normal(size=(3, len(names))) * 1e5
    state = messages.state_msg(t_ns, names, values[0], values[1], values[2])
    packed = wire.joint_state(t_ns, names, *values.tolist())
    assert deserialize_message(packed, JointState) == state
    assert len(packed) <= len(serialize_message(state))
    for source in ("", "pid", "emergency_stop", "pid_fallback_x"):
        msg = messages.pressures_msg(t_ns, names, values[2], source)
        assert deserialize_message(wire.pressures(t_ns, names, values[2].tolist(), source), JointState) == msg


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("names", NAMES[1:])
def test_references_and_clock_pack_as_rclpy_serializes_them(t_ns: int, names: list[str]) -> None:
    rng = np.random.default_rng(t_ns % 89)
    values = rng.normal(size=(3, len(names)))
    msg = messages.reference_msg(t_ns, names, values[0], values[1], values[2])
    packed = wire.reference(t_ns, names, *values.tolist())
    back = deserialize_message(packed, JointTrajectory)
    assert back == msg and list(back.points[0].positions) == values[0].tolist()
    assert deserialize_message(wire.clock(t_ns), Clock) == Clock(clock=messages.time_msg(t_ns))


def test_a_packed_state_reads_back_with_its_values() -> None:
    packed = wire.joint_state(123_456_789_000, ["contraction"], [0.0612], [-0.25], [4.12], "src")
    back = deserialize_message(packed, JointState)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (123, 456_789_000, "src")
    assert (list(back.position), list(back.velocity), list(back.effort)) == ([0.0612], [-0.25], [4.12])
