"""`reference`: publishes the scenario's desired outputs with their derivatives.

It publishes the reference of tick k+1 when it sees the state of tick k (and tick 0
once connected), so the controller never waits on an extra hop. Only the plant's states
count: a second publisher on `state` is ignored (`pam_ros.provenance`), else every stray
state got a reference of its own, which a controller could run on.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from pam_control.reference import load_scenario
from pam_interfaces import messages, topics
from pam_interfaces.rig import rig_section
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.endpoints import role_endpoints
from pam_ros.params import node_kwargs, node_parameters, parameter
from pam_ros.provenance import RunPublisher
from pam_ros.runner import NodeSpec, run_nodes

NS_PER_S = messages.NS_PER_S


class ReferenceNode(Node):
    """Adapts a `ReferenceGenerator` to the reference topic."""

    def __init__(self) -> None:
        super().__init__("reference", **node_kwargs())
        parameters = node_parameters(self)
        self.rig = rig_section(parameters)
        scenario = str(parameter(self, "run.scenario", self.rig.defaults.scenario))
        self.generator = load_scenario(parameters, scenario, len(self.rig.outputs))
        self.period_ns = round(self.rig.timing.period_s * NS_PER_S)
        self.lockstep = self.rig.timing.lockstep
        self.start_ns: int | None = 0 if self.lockstep else None
        ns = self.rig.namespace
        self.endpoints = role_endpoints(self, "reference", ns, {topics.STATE: self.on_state}, lockstep=self.lockstep)
        self.pub = self.endpoints.publishers[topics.REFERENCE]
        self.state_source = RunPublisher(self, topics.resolve(ns, topics.STATE), topics.STATE, ns)
        self.barrier = GraphBarrier(
            self,
            "reference",
            ns,
            lockstep=self.lockstep,
            before_announce=self.publish_first,
            on_ready=self.state_source.graph_started,
        )
        self.barrier.watch(self.endpoints)

    def publish_first(self) -> None:
        """In lockstep the first tick's reference is out before the first state."""
        if self.lockstep:
            self.publish(0)

    def on_state(self, msg: JointState, info: Any) -> None:
        if not self.state_source.accepts(info):
            return
        t_ns = messages.stamp_ns(msg.header.stamp)
        if self.start_ns is None:
            self.start_ns = t_ns
            self.publish(t_ns)
        self.publish(t_ns + self.period_ns)

    def publish(self, t_ns: int) -> None:
        ref = self.generator((t_ns - (self.start_ns or 0)) / NS_PER_S)
        self.pub.publish(messages.reference_msg(t_ns, self.rig.outputs, ref.position, ref.velocity, ref.acceleration))

    def close(self) -> None:
        wait_acked([self.pub])


NODE_SPEC = NodeSpec(ReferenceNode, close=lambda n: n.close())


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
