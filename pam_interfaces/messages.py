"""numpy <-> message helpers and time conversions; message classes only, no rclpy node.

Pressure vectors travel as sensor_msgs/JointState with `name` = chamber names and
`effort` = gauge pressure in Pa: a stamped, named vector of one standard type.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NS_PER_S = 1_000_000_000


def time_msg(t_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (exact, no float rounding)."""
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def pressures_msg(t_ns: int, chambers: Sequence[str], pressures_pa: np.ndarray, source: str = "") -> JointState:
    """A pressure vector [Pa] for `chambers`, stamped `t_ns`; `header.frame_id` names its source
    (the controller of a setpoint; the controller, or `watchdog`, whose pressure was applied)."""
    msg = JointState()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = source
    msg.name = list(chambers)
    msg.effort = [float(p) for p in pressures_pa]
    return msg


def pressures_of(msg: JointState, chambers: Sequence[str]) -> np.ndarray:
    """Pressure vector [Pa] in `chambers` order; raises ValueError naming what is wrong."""
    if list(msg.name) != list(chambers):
        raise ValueError(f"pressure message names {list(msg.name)} do not match chambers {list(chambers)}")
    if len(msg.effort) != len(chambers):
        raise ValueError(f"pressure message has {len(msg.effort)} values for {len(chambers)} chambers")
    return np.asarray(msg.effort, dtype=float)


def state_msg(
    t_ns: int, outputs: Sequence[str], position: np.ndarray, velocity: np.ndarray, effort: np.ndarray
) -> JointState:
    """Measured outputs (position, velocity, force/torque), stamped `t_ns`."""
    msg = JointState()
    msg.header.stamp = time_msg(t_ns)
    msg.name = list(outputs)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def reference_msg(
    t_ns: int, outputs: Sequence[str], position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray
) -> JointTrajectory:
    """Desired outputs and their first two derivatives at `t_ns`, as one trajectory point."""
    msg = JointTrajectory()
    msg.header.stamp = time_msg(t_ns)
    msg.joint_names = list(outputs)
    point = JointTrajectoryPoint()
    point.positions = [float(v) for v in position]
    point.velocities = [float(v) for v in velocity]
    point.accelerations = [float(v) for v in acceleration]
    msg.points = [point]
    return msg


def reference_of(msg: JointTrajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration) of the first point of a reference message."""
    if not msg.points:
        raise ValueError("reference message has no trajectory point")
    point = msg.points[0]
    n = len(msg.joint_names)
    arrays = [np.asarray(v, dtype=float) for v in (point.positions, point.velocities, point.accelerations)]
    if any(len(a) != n for a in arrays):
        raise ValueError("reference point arrays do not match joint_names")
    return arrays[0], arrays[1], arrays[2]
