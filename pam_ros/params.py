"""Node options and parameter reads: the whole rig YAML (`/**` wildcard) as a node's parameters."""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from pam_interfaces.config import unflatten


def node_parameters(node: Node) -> dict[str, Any]:
    """All parameters of `node` (declared from overrides) as a nested mapping."""
    flat = {name: p.value for name, p in node.get_parameters_by_prefix("").items() if name != "use_sim_time"}
    return unflatten(flat)


def node_kwargs() -> dict[str, Any]:
    """Node options that make the whole rig YAML (`/**` wildcard) visible as parameters."""
    return {"automatically_declare_parameters_from_overrides": True, "allow_undeclared_parameters": True}


def parameter(node: Node, name: str, default: Any) -> Any:
    """A run-level parameter (e.g. `graph.roles`), falling back to `default`."""
    if node.has_parameter(name):
        return node.get_parameter(name).value
    node.declare_parameter(name, default)
    return default
