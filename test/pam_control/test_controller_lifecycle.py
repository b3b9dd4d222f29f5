"""The controller node's lifecycle over real rclpy, in-process: on_cleanup and on_shutdown destroy
everything on_configure made, so configure -> cleanup -> configure does not duplicate endpoints."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[2] / "config"
NAMESPACE = "/pam"
SUBSCRIBED = ("state", "pressure/measured", "reference", "pressure/applied", "graph_ready")
PUBLISHED = ("pressure/setpoint", "graph_ready")
DIAGNOSTICS = "/diagnostics"


@pytest.fixture
def rclpy_context(ros_domain: int) -> Iterator[None]:
    """rclpy initialised on this test's domain with the single_pam rig as parameters, no autostart."""
    import rclpy

    rclpy.init(
        args=["--ros-args", "--params-file", str(CONFIG / "single_pam.yaml"), "-p", "controller.autostart:=false"]
    )
    yield
    rclpy.shutdown()


def make_node():
    from pam_control.controller_node import ControllerNode

    return ControllerNode("pid")


def topic(name: str) -> str:
    return name if name.startswith("/") else f"{NAMESPACE}/{name}"


def own_endpoints(node) -> dict[str, int]:
    """How many publishers ('pub ...') and subscriptions ('sub ...') the node holds on the controller's
    topics, as rclpy lists them, and its timers."""
    counts = {f"pub {t}": sum(p.topic_name == topic(t) for p in node.publishers) for t in (*PUBLISHED, DIAGNOSTICS)}
    counts.update({f"sub {t}": sum(s.topic_name == topic(t) for s in node.subscriptions) for t in SUBSCRIBED})
    counts["timers"] = len(list(node.timers))
    return counts


def graph_endpoints(node) -> dict[str, int]:
    """The same counts as the ROS graph reports them for this node (what another node would discover)."""
    name = node.get_name()
    counts = {
        f"pub {t}": sum(i.node_name == name for i in node.get_publishers_info_by_topic(topic(t)))
        for t in (*PUBLISHED, DIAGNOSTICS)
    }
    counts.update(
        {
            f"sub {t}": sum(i.node_name == name for i in node.get_subscriptions_info_by_topic(topic(t)))
            for t in SUBSCRIBED
        }
    )
    return counts


def settled_graph_endpoints(node, want: dict[str, int], timeout_s: float = 5.0) -> dict[str, int]:
    """`graph_endpoints` once it equals `want` or after `timeout_s` (the graph cache follows asynchronously)."""
    deadline = time.monotonic() + timeout_s
    while (counts := graph_endpoints(node)) != want and time.monotonic() < deadline:
        time.sleep(0.05)
    return counts


ONE_SET = {**{f"pub {t}": 1 for t in (*PUBLISHED, DIAGNOSTICS)}, **{f"sub {t}": 1 for t in SUBSCRIBED}}
NONE = dict.fromkeys(ONE_SET, 0)


def test_configure_cleanup_configure_activate_makes_one_set_of_endpoints(rclpy_context: None) -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    node = make_node()
    try:
        assert own_endpoints(node) == {**NONE, "timers": 0}
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert own_endpoints(node) == {**ONE_SET, "timers": 1}  # the barrier's poll timer
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert own_endpoints(node) == {**NONE, "timers": 0}
        assert settled_graph_endpoints(node, NONE) == NONE
        assert node.sync is None and node.law is None and node.barrier is None and node.diagnostics is None
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert own_endpoints(node) == {**ONE_SET, "timers": 1}
        assert settled_graph_endpoints(node, ONE_SET) == ONE_SET
        setpoint = next(p for p in node.publishers if p.topic_name == topic("pressure/setpoint"))
        assert setpoint is node.setpoint_pub  # the live one is the lifecycle publisher of this configuration
    finally:
        node.destroy_node()


@pytest.mark.slow
def test_reconfigured_controller_answers_each_tick_once(rclpy_context: None) -> None:
    """After configure -> cleanup -> configure -> activate, one tick of inputs gives one setpoint."""
    import numpy as np
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    node = make_node()
    # the plant and the reference node, by their names: the controller takes its inputs only from them
    # before the run's graph is up (pam_ros.provenance)
    probe = Node("plant_sim", namespace=NAMESPACE)
    reference_probe = Node("reference", namespace=NAMESPACE)
    executor = SingleThreadedExecutor()
    try:
        node.trigger_configure()
        node.trigger_cleanup()
        node.trigger_configure()
        node.trigger_activate()
        got: list[JointState] = []
        probe.create_subscription(JointState, topic("pressure/setpoint"), got.append, STREAM_QOS)
        state_pub = probe.create_publisher(JointState, topic("state"), STREAM_QOS)
        pressure_pub = probe.create_publisher(JointState, topic("pressure/measured"), STREAM_QOS)
        reference_pub = reference_probe.create_publisher(JointTrajectory, topic("reference"), STREAM_QOS)
        executor.add_node(node)
        executor.add_node(probe)
        executor.add_node(reference_probe)
        deadline = time.monotonic() + 10.0
        pubs = (state_pub, pressure_pub, reference_pub)
        while any(p.get_subscription_count() < 1 for p in pubs) or node.setpoint_pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "endpoints never matched"
            executor.spin_once(timeout_sec=0.02)
        rig = node.rig
        state = messages.state_msg(0, rig.outputs, np.zeros(1), np.zeros(1), np.zeros(1))
        reference_pub.publish(messages.reference_msg(0, rig.outputs, np.full(1, 0.01), np.zeros(1), np.zeros(1)))
        pressure_pub.publish(messages.pressures_msg(0, rig.chambers, np.full(1, 100_000.0), "plant"))
        state_pub.publish(state)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert len(got) == 1
        assert messages.stamp_ns(got[0].header.stamp) == 0 and got[0].header.frame_id == "pid"
        assert node.ticks == 1
    finally:
        executor.shutdown()
        probe.destroy_node()
        reference_probe.destroy_node()
        node.destroy_node()


@pytest.mark.parametrize("reach", ["unconfigured", "inactive", "active"])
def test_shutdown_from_each_state_destroys_every_endpoint(rclpy_context: None, reach: str) -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    node = make_node()
    try:
        if reach in ("inactive", "active"):
            node.trigger_configure()
        if reach == "active":
            node.trigger_activate()
        assert node._state_machine.current_state[1] == reach
        assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
        assert node._state_machine.current_state[1] == "finalized"
        assert own_endpoints(node) == {**NONE, "timers": 0}
        assert settled_graph_endpoints(node, NONE) == NONE
        assert not node.active
        node.close()  # the way out (run_node) still works after shutdown: nothing left to flush
    finally:
        node.destroy_node()


def test_an_unconfigured_controller_names_the_sender_checked_topics_it_will_read(rclpy_context: None) -> None:
    """`executor: events` with `controller.autostart:=false`: the runner picks the executor before the
    node is configured, so the controller names its `(msg, info)` topics ahead (naming none would get it
    an EventsExecutor, whose spin dies with SystemError at the first input after configure)."""
    from pam_ros.runner import message_info_topics

    node = make_node()
    try:
        assert message_info_topics([node]) == ["state", "pressure/measured", "reference", "pressure/applied"]
        node.trigger_configure()
        assert sorted(message_info_topics([node])) == sorted(topic(t) for t in SUBSCRIBED if t != "graph_ready")
    finally:
        node.destroy_node()


@pytest.mark.slow
def test_a_reconfigure_keeps_the_rightful_publisher_of_each_input(rclpy_context: None) -> None:
    """A stray that publishes `state` first after cleanup -> configure -> activate (anyone
    may call the lifecycle services) does not take the topic from the plant. Ticks 0 and 1 from the
    plant (position 0, reference 10 then 11 mm) give setpoints A; after the reconfigure a stray's state (position
    1 m) comes before each of the plant's, the same two ticks again: the setpoints are A again, from
    the plant's states. The bindings last the node's life (and the plant is known by its name): made anew
    on configure, the stray's states would be taken, the plant's dropped as foreign, and the law run on
    the stray's 1 m (over DDS: 295 setpoints from a forged position, up to 572 kPa applied, the plant
    30.9 mm off its in-process run)."""
    import numpy as np
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    node = make_node()
    # the run's nodes by their names (pam_ros.provenance), and a stray
    plant, reference, regulator = (Node(n, namespace=NAMESPACE) for n in ("plant_sim", "reference", "regulator"))
    stray = Node("stray")
    executor = SingleThreadedExecutor()
    got: list[JointState] = []
    plant.create_subscription(JointState, topic("pressure/setpoint"), got.append, STREAM_QOS)
    state_pub = plant.create_publisher(JointState, topic("state"), STREAM_QOS)
    pressure_pub = plant.create_publisher(JointState, topic("pressure/measured"), STREAM_QOS)
    reference_pub = reference.create_publisher(JointTrajectory, topic("reference"), STREAM_QOS)
    applied_pub = regulator.create_publisher(JointState, topic("pressure/applied"), STREAM_QOS)
    stray_pub = stray.create_publisher(JointState, topic("state"), STREAM_QOS)
    for n in (node, plant, reference, regulator, stray):
        executor.add_node(n)

    def spin(seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)

    def two_ticks(stray_first: bool) -> list[float]:
        deadline = time.monotonic() + 10.0
        pubs = (state_pub, pressure_pub, reference_pub, applied_pub, stray_pub)
        while (
            any(p.get_subscription_count() < 1 for p in pubs)
            or node.setpoint_pub.get_subscription_count() < 1
            or node.subscriptions_by_topic["state"].get_publisher_count() < 2  # this configuration's reader
        ):
            assert time.monotonic() < deadline, "endpoints never matched"
            executor.spin_once(timeout_sec=0.02)
        rig, period_ns = node.rig, round(node.rig.timing.period_s * 1e9)
        got.clear()
        for k, wanted in enumerate((0.01, 0.011)):  # tick 1's setpoint depends on the position
            t_ns = k * period_ns
            if stray_first:
                stray_pub.publish(messages.state_msg(t_ns, rig.outputs, np.ones(1), np.zeros(1), np.zeros(1)))
                spin(0.3)
            if k:
                applied_pub.publish(messages.pressures_msg(0, rig.chambers, np.array([got[-1].effort[0]]), "pid"))
            reference_pub.publish(
                messages.reference_msg(t_ns, rig.outputs, np.full(1, wanted), np.zeros(1), np.zeros(1))
            )
            pressure_pub.publish(messages.pressures_msg(t_ns, rig.chambers, np.full(1, 100_000.0), "plant"))
            state_pub.publish(messages.state_msg(t_ns, rig.outputs, np.zeros(1), np.zeros(1), np.zeros(1)))
            spin(0.5)
        return [m.effort[0] for m in got]

    try:
        node.trigger_configure()
        node.trigger_activate()
        expected = two_ticks(stray_first=False)
        assert len(expected) == 2  # (from the stray's 1 m at tick 1: 50 kPa, not 61 kPa)
        node.trigger_deactivate()
        node.trigger_cleanup()
        node.trigger_configure()
        node.trigger_activate()
        assert two_ticks(stray_first=True) == expected  # the plant's states, not the stray's 1 m
        assert sum(s.dropped for s in node.sources.values()) == 2  # the stray's two states
    finally:
        executor.shutdown()
        for n in (plant, reference, regulator, stray, node):
            n.destroy_node()
