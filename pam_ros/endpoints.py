"""A role's publishers and subscriptions, made from the contract (`topics.GRAPH`).

`role_endpoints(node, "regulator", namespace, {topics.SETPOINT: on_setpoint, ...}, lockstep=...)`
creates every publisher the contract gives the role and one subscription per topic it reads in
the run's timing mode (`topics.TopicSpec.readers`), with
the names resolved in the rig namespace and the QoS of the topic's kind; `barrier.watch(...)`
then watches exactly those. A node thus never spells a topic name, type or QoS itself.

Subscriptions are data subscriptions (served by the lean loop of `pam_ros.data_loop`), created
in the order of the `callbacks` mapping: that order is the order the data loop takes
messages that arrived together, so it is kept as the node gives it.
"""

from __future__ import annotations

import importlib
import weakref
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from pam_interfaces import topics
from pam_ros.data_loop import DataCallbackGroup
from pam_ros.qos import STREAM_QOS, qos

_DATA_GROUPS: weakref.WeakKeyDictionary[Node, DataCallbackGroup] = weakref.WeakKeyDictionary()


def data_subscription(
    node: Node, msg_type: Any, topic: str, callback: Callable[..., None], qos_profile: Any = STREAM_QOS
) -> Subscription:
    """A stream subscription of the graph's data (state, pressures, reference, setpoints).

    It is served by the lean data loop of `run_node` (see `pam_ros.data_loop`).
    """
    return node.create_subscription(msg_type, topic, callback, qos_profile, callback_group=_data_group(node))


def _data_group(node: Node) -> DataCallbackGroup:
    """The node's one DataCallbackGroup (created on first use)."""
    return _DATA_GROUPS.setdefault(node, DataCallbackGroup())


def wall_timer(node: Node, period_s: float, callback: Callable[[], None], *, data: bool = False) -> Timer:
    """A timer on the steady clock: it fires even before /clock starts (use_sim_time nodes).

    `data=True`: a timer of the loop (realtime tick, watchdog, the plant's publisher check), served with the data
    topics by the lean loop of `run_node`."""
    return node.create_timer(
        period_s,
        callback,
        callback_group=_data_group(node) if data else None,
        clock=Clock(clock_type=ClockType.STEADY_TIME),
    )


def message_class(msg_type: str) -> Any:
    """`pkg/msg/Name` (as in `topics.GRAPH`) -> the generated Python class: the one such lookup
    (endpoints, recorder, replay, live, controller)."""
    package, _, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def published_by(role: str) -> tuple[topics.TopicSpec, ...]:
    """The contract's topics `role` publishes (operator topics, publisher "*", belong to no role)."""
    return tuple(entry for entry in topics.GRAPH if entry.publisher == role)


def subscribed_by(role: str, *, lockstep: bool) -> tuple[topics.TopicSpec, ...]:
    """The contract's topics `role` subscribes to in lockstep (True) or realtime (False) mode."""
    return tuple(entry for entry in topics.GRAPH if role in entry.readers(lockstep))


@dataclass
class Endpoints:
    """A role's endpoints by contract topic name (`topics.STATE`, ...), as the barrier watches them."""

    publishers: dict[str, Publisher] = field(default_factory=dict)
    subscriptions: dict[str, Subscription] = field(default_factory=dict)

    def all(self) -> list[Publisher | Subscription]:
        """Every endpoint (to destroy them, e.g. in a lifecycle node's on_cleanup)."""
        return [*self.publishers.values(), *self.subscriptions.values()]


def role_endpoints(
    node: Node,
    role: str,
    namespace: str,
    callbacks: Mapping[str, Callable[..., None]],
    *,
    lockstep: bool,
    direct: Collection[str] = (),
) -> Endpoints:
    """Create `role`'s publishers and subscriptions of the contract on `node`.

    `callbacks` maps each topic the role subscribes to (per `topics.GRAPH`, in the timing mode
    `lockstep`) to its callback (`callback(msg)` or `callback(msg, info)`); a topic missing or extra
    is a programming error (ValueError naming it). Publishers come in contract order, subscriptions
    in `callbacks` order.
    `direct`: topics the node gets by a direct call from another node of its process (the fused
    rig side, `pam_sim.rig_side_node`): no subscription is made for them.
    """
    wanted = {entry.name for entry in subscribed_by(role, lockstep=lockstep)}
    mode = "lockstep" if lockstep else "realtime"
    if missing := sorted(wanted - set(callbacks)):
        raise ValueError(f"role {role!r} subscribes to {missing} per topics.GRAPH ({mode}): no callback given")
    if extra := sorted(set(callbacks) - wanted):
        raise ValueError(f"role {role!r} does not subscribe to {extra} per topics.GRAPH ({mode})")
    endpoints = Endpoints()
    for entry in published_by(role):
        endpoints.publishers[entry.name] = node.create_publisher(
            message_class(entry.msg_type), topics.resolve(namespace, entry.name), qos(entry.qos)
        )
    for name, callback in callbacks.items():
        if name in direct:
            continue
        entry = topics.spec(name)
        endpoints.subscriptions[name] = data_subscription(
            node, message_class(entry.msg_type), topics.resolve(namespace, name), callback, qos(entry.qos, reader=True)
        )
    return endpoints
