"""Node options and parameter reads: the whole rig YAML (`/**` wildcard) as a node's parameters,
fixed for the run.

Every parameter a node has is declared read-only: the overrides (rig YAML, run_params.yaml,
`-p name:=value`, `use_sim_time`) when the node is frozen (`freeze_parameters`, which
`node_parameters` and `parameter` call), a run-level one read later (`parameter`) with its
default. Undeclared names are refused (no `allow_undeclared_parameters`). So a `set_parameters`
from anyone fails naming the parameter ("Trying to set a read-only parameter"), `ros2 param
describe` shows "Read only: true", and the parameter server never shows a value the node does not
apply. The node's parameter services are `pam_ros.param_service.BoundedParameterService` (rclpy's
six, with a bound on names per request), started by `freeze_parameters`.
"""

from __future__ import annotations

import weakref
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from pam_interfaces.config import unflatten
from pam_ros.param_service import BoundedParameterService
from pam_ros.rclpy_private import parameter_overrides

USE_SIM_TIME = "use_sim_time"
_services: weakref.WeakKeyDictionary[Node, BoundedParameterService | None] = weakref.WeakKeyDictionary()


def node_kwargs() -> dict[str, Any]:
    """Node options for `freeze_parameters`: nothing declared by rclpy, undeclared names refused,
    rclpy's unbounded parameter services replaced by the bounded ones. A node made with these has
    no parameters and no parameter services until `freeze_parameters` (which `node_parameters` and
    `parameter` call): one that reads neither calls it after `super().__init__`."""
    return {
        "automatically_declare_parameters_from_overrides": False,
        "allow_undeclared_parameters": False,
        "start_parameter_services": False,
    }


def read_only() -> ParameterDescriptor:
    return ParameterDescriptor(read_only=True)


def freeze_parameters(node: Node, *, serve: bool = True) -> BoundedParameterService | None:
    """Declare every override of `node` read-only and, with `serve`, start its bounded parameter services;
    once per node (later calls return what the first made). `use_sim_time` (declared writable by rclpy's
    time source, with its override) is declared again, read-only, with the value it has. Without `serve`
    the node has no parameter services of its own: the realtime loop's nodes, whose parameters another
    process serves (`pam_loop.param_host`), so that no parameter request takes the loop process's GIL."""
    if node in _services:
        return _services[node]
    overrides = parameter_overrides(node)
    node.declare_parameters(
        "", [(name, p.value, read_only()) for name, p in overrides.items() if not node.has_parameter(name)]
    )
    if node.has_parameter(USE_SIM_TIME) and not node.describe_parameter(USE_SIM_TIME).read_only:
        value = node.get_parameter(USE_SIM_TIME).value
        node.undeclare_parameter(USE_SIM_TIME)
        node.declare_parameter(USE_SIM_TIME, value, read_only(), ignore_override=True)
    service = _services[node] = BoundedParameterService(node) if serve else None
    return service


def parameter_service(node: Node) -> BoundedParameterService:
    """The bounded parameter services of `node` (frozen first if it was not); a node frozen without
    them (`serve=False`) has none: ValueError."""
    service = freeze_parameters(node)
    if service is None:
        raise ValueError(f"{node.get_name()}: its parameters are served by another process")
    return service


def node_parameters(node: Node) -> dict[str, Any]:
    """All parameters of `node` (its overrides, frozen) as a nested mapping."""
    freeze_parameters(node)
    flat = {name: p.value for name, p in node.get_parameters_by_prefix("").items() if name != USE_SIM_TIME}
    return unflatten(flat)


def parameter(node: Node, name: str, default: Any) -> Any:
    """A run-level parameter (e.g. `graph.roles`): its override, else `default`, declared read-only."""
    freeze_parameters(node)
    if node.has_parameter(name):
        return node.get_parameter(name).value
    node.declare_parameter(name, default, read_only())
    return default
