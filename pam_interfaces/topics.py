"""Topic names, message types, QoS and who publishes what: the graph contract.

Names are relative to the rig namespace (default `/pam`) except `/clock` and
`/diagnostics`. All messages are standard ROS 2 types; every measurement or
command carries `header.stamp` = the simulation (or wall) time it refers to.

| topic | type | publisher | content (SI) |
|---|---|---|---|
| state | sensor_msgs/JointState | plant | name = outputs; position [m, rad], velocity [m/s, rad/s], effort [N, N m] |
| reference | trajectory_msgs/JointTrajectory | reference | one point: positions, velocities, accelerations |
| pressure/setpoint | sensor_msgs/JointState | controller | name = chambers, effort = gauge pressure [Pa] |
| pressure/applied | sensor_msgs/JointState | regulator | name = chambers, effort = gauge pressure let through [Pa] |
| pressure/measured | sensor_msgs/JointState | plant | name = chambers, effort = chamber gauge pressure [Pa] |
| active_controller | std_msgs/String | regulator | the controller the selector lets through (latched, one value) |
| select_controller | std_msgs/String | operator | switch request: `name` (next tick) or `name@t` (at sim time t s) |
| emergency_stop | std_msgs/Bool | operator | true: safe pressure, latched until `false`, then `regulator/reset` |
| regulator/emergency_stop | std_srvs/Trigger (service) | regulator | the same stop, held until `release_stop` |
| graph_ready | std_msgs/String | every node | role name once all its connections are matched (latched) |
| /clock | rosgraph_msgs/Clock | plant | simulation time (lockstep mode) |
| /diagnostics | diagnostic_msgs/DiagnosticArray | every node | timeouts, clip counts, compute time |

In a bag, `foreign/<topic>` (e.g. /pam/foreign/state) holds what a second publisher sent on a
topic of the plant, the regulator or the reference (`pam_tools.bags.recorder_node`).
"""

from __future__ import annotations

from dataclasses import dataclass

STATE = "state"
REFERENCE = "reference"
SETPOINT = "pressure/setpoint"
APPLIED = "pressure/applied"
MEASURED = "pressure/measured"
ACTIVE_CONTROLLER = "active_controller"
SELECT_CONTROLLER = "select_controller"
EMERGENCY_STOP = "emergency_stop"
RESET_SERVICE = "regulator/reset"
EMERGENCY_STOP_SERVICE = "regulator/emergency_stop"
RELEASE_STOP_SERVICE = "regulator/release_stop"
GRAPH_READY = "graph_ready"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"

JOINT_STATE = "sensor_msgs/msg/JointState"
TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
STRING = "std_msgs/msg/String"
BOOL = "std_msgs/msg/Bool"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

ROLES = ("plant", "regulator", "reference", "controller", "recorder")
# roles of which a run has exactly one node: their topics have one rightful publisher (pam_ros.provenance),
# a node of one of these names in the rig namespace (the executables' names: pam_tools.run.executables)
NODE_NAMES: dict[str, tuple[str, ...]] = {
    "plant": ("plant_sim", "plant_daq"),
    "regulator": ("regulator",),
    "reference": ("reference",),
}
SINGLE_NODE_ROLES = tuple(NODE_NAMES)
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose node is not (yet) discovered
FOREIGN = "foreign"  # bag only: `<namespace>/foreign/<topic>` holds what a stray sent on a single-node topic


@dataclass(frozen=True)
class TopicSpec:
    """One edge set of the graph: a topic, its type, QoS kind, publisher and subscribers.

    `lockstep_only`: those of `subscribers` that read the topic in lockstep only (the regulator's
    `state`: its clock there; in realtime its clock is the wall clock and it has no `state`
    subscription). Who reads a topic in a mode: `readers(lockstep)`; every reader count of the
    graph (start-up barrier, `pam_ros.endpoints.role_endpoints`) goes through it."""

    name: str
    msg_type: str
    qos: str  # "stream" (reliable, deep), "latched" (reliable, transient local)
    publisher: str
    subscribers: tuple[str, ...]
    lockstep_only: tuple[str, ...] = ()

    def readers(self, lockstep: bool) -> tuple[str, ...]:
        """The roles that subscribe to this topic in lockstep (True) or realtime (False) mode."""
        if lockstep:
            return self.subscribers
        return tuple(role for role in self.subscribers if role not in self.lockstep_only)


GRAPH: tuple[TopicSpec, ...] = (
    TopicSpec(CLOCK, CLOCK_TYPE, "stream", "plant", ("recorder",)),
    # the regulator: its clock in lockstep (the tick it serves, held ticks); in realtime it runs on the wall
    # clock and needs no state (1 of the ~13 deliveries of a realtime period, bench/deliveries.py)
    TopicSpec(
        STATE,
        JOINT_STATE,
        "stream",
        "plant",
        ("controller", "regulator", "reference", "recorder"),
        lockstep_only=("regulator",),
    ),
    TopicSpec(MEASURED, JOINT_STATE, "stream", "plant", ("controller", "recorder")),
    TopicSpec(REFERENCE, TRAJECTORY, "stream", "reference", ("controller", "recorder")),
    TopicSpec(SETPOINT, JOINT_STATE, "stream", "controller", ("regulator", "recorder")),
    TopicSpec(APPLIED, JOINT_STATE, "stream", "regulator", ("plant", "controller", "recorder")),
    TopicSpec(ACTIVE_CONTROLLER, STRING, "latched", "regulator", ("recorder",)),
    TopicSpec(SELECT_CONTROLLER, STRING, "stream", "*", ("regulator", "recorder")),
    TopicSpec(EMERGENCY_STOP, BOOL, "stream", "*", ("regulator", "recorder")),
    TopicSpec(DIAGNOSTICS, DIAGNOSTIC_ARRAY, "stream", "*", ("recorder",)),
)


def resolve(namespace: str, topic: str) -> str:
    """Absolute topic name of `topic` in the rig namespace."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def foreign_topic(namespace: str, topic: str) -> str:
    """Where the recorder keeps a second publisher's messages on a topic one node of the run
    publishes (e.g. /pam/foreign/state): in the bag, out of the run's record."""
    return resolve(namespace, f"{FOREIGN}/{topic.lstrip('/')}")


def spec(topic: str) -> TopicSpec:
    """The contract entry of `topic`."""
    for entry in GRAPH:
        if entry.name == topic:
            return entry
    raise KeyError(topic)


# Roles that subscribe to every topic of the contract (the live view, `pam_tools.live.node`). They count
# in a publisher's barrier, so that their readers cannot stand in for a missing controller's.
OBSERVERS = ("live",)


def expected_subscribers(topic: str, roles: tuple[str, ...], *, lockstep: bool) -> int:
    """How many nodes of the run subscribe to `topic` in its timing mode; `roles` lists one entry per node."""
    return sum(roles.count(r) for r in (*spec(topic).readers(lockstep), *OBSERVERS))


def expected_publishers(topic: str, roles: tuple[str, ...]) -> int:
    """How many nodes of the run publish `topic` (0 for operator topics such as select_controller)."""
    return roles.count(spec(topic).publisher)
