"""An rclpy context of its own (in the test's own ROS domain) and nodes in it, torn down after the test."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter


@pytest.fixture
def ros_context(ros_domain: int) -> Iterator[Context]:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    context.try_shutdown()


@pytest.fixture
def make_node(ros_context: Context) -> Iterator[Callable[..., Node]]:
    """`make_node(name, **parameters)`: a node in the test's context; dots in names as `__` (graph__roles)."""
    nodes: list[Node] = []

    def make(name: str, **parameters: Any) -> Node:
        overrides = [Parameter(key.replace("__", "."), value=value) for key, value in parameters.items()]
        node = Node(
            name,
            context=ros_context,
            parameter_overrides=overrides,
            automatically_declare_parameters_from_overrides=True,
        )
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()
