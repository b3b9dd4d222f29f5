"""A node's parameter services with a bound on each request: rclpy's six, served here.

rclpy's `ParameterService` (`rclpy/parameter_service.py`) answers a request of any size in the
node's executor, one Python lookup per name: a `get_parameters` naming 200,000 parameters, sent to
the plant, the regulator and pid at once, took 47 s to answer and left the regulator without output
for 17 s at start-up. These are the same six services (same names, types and QoS), each refusing
at once a request naming more than `MAX_NAMES` parameters (or prefixes): an empty answer (get,
describe, types, list) or one failed `SetParametersResult` naming why (set), and a throttled log
line. Below the bound they answer as rclpy's do. Every refusal, of a size or of a change (read-only
or undeclared: `pam_ros.params` declares every parameter read-only), is counted (`refused`).

The bound covers the node's work per request; the request itself is still received and
deserialized by the RMW before any of this runs (`bench/param_flood.py` measures the whole).
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import ListParametersResult, SetParametersResult
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.exceptions import ParameterNotDeclaredException, ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameters

from pam_ros.logs import ThrottledLog

if TYPE_CHECKING:
    from rclpy.node import Node

# names (or parameters, or prefixes) per request; a shipped rig has at most 170 parameters per node,
# so `ros2 param dump` (every name in one get_parameters) stays well inside
MAX_NAMES = 1024
SERVICE_NAMES = (
    "describe_parameters",
    "get_parameters",
    "get_parameter_types",
    "list_parameters",
    "set_parameters",
    "set_parameters_atomically",
)


class BoundedParameterService:
    """rclpy's parameter services for `node`, with at most `max_names` names per request."""

    def __init__(self, node: Node, max_names: int = MAX_NAMES, served_as: str | None = None) -> None:
        """`served_as`: the node whose parameters these are, when it is another (`pam_loop.param_host`)."""
        self._node = weakref.ref(node)
        self.max_names = max_names
        self.refused = 0  # requests refused for their size, and parameter changes refused
        self.too_large = 0  # of those, requests refused for their size
        self._log = ThrottledLog(node.get_logger())
        name = served_as or node.get_name()
        callbacks: dict[str, tuple[Any, Any]] = {
            "describe_parameters": (DescribeParameters, self._describe),
            "get_parameters": (GetParameters, self._get),
            "get_parameter_types": (GetParameterTypes, self._types),
            "list_parameters": (ListParameters, self._list),
            "set_parameters": (SetParameters, self._set),
            "set_parameters_atomically": (SetParametersAtomically, self._set_atomically),
        }
        self.services = [
            node.create_service(srv_type, f"{name}/{service}", callback, qos_profile=qos_profile_parameters)
            for service, (srv_type, callback) in callbacks.items()
        ]

    @property
    def node(self) -> Node:
        node = self._node()
        if node is None:
            raise ReferenceError("the node of these parameter services is gone")
        return node

    def _too_many(self, service: str, count: int) -> bool:
        """True (counted, logged) if a request naming `count` parameters is over the bound."""
        if count <= self.max_names:
            return False
        self.refused += 1
        self.too_large += 1
        self._log.error(
            f"{service} too large", f"refused {service} naming {count} parameters (at most {self.max_names})"
        )
        return True

    def _refused_change(self, result: SetParametersResult, names: str) -> SetParametersResult:
        if not result.successful:
            self.refused += 1
            self._log.error("set_parameters", f"refused set_parameters ({names[:200]}): {result.reason}")
        return result

    def _describe(self, request: Any, response: Any) -> Any:
        if self._too_many("describe_parameters", len(request.names)):
            return response
        node = self.node
        try:
            response.descriptors = [node.describe_parameter(name) for name in request.names]
        except ParameterNotDeclaredException:
            response.descriptors = []  # as rclpy's: nothing if one name is not declared
        return response

    def _get(self, request: Any, response: Any) -> Any:
        if self._too_many("get_parameters", len(request.names)):
            return response
        node = self.node
        try:
            response.values = [node.get_parameter(name).get_parameter_value() for name in request.names]
        except (ParameterNotDeclaredException, ParameterUninitializedException):
            response.values = []
        return response

    def _types(self, request: Any, response: Any) -> Any:
        if self._too_many("get_parameter_types", len(request.names)):
            return response
        node = self.node
        try:
            response.types = [node.get_parameter_type(name) for name in request.names]
        except ParameterNotDeclaredException:
            response.types = []
        return response

    def _list(self, request: Any, response: Any) -> Any:
        if self._too_many("list_parameters", len(request.prefixes)):
            return response
        try:
            response.result = self.node.list_parameters(list(request.prefixes), request.depth)
        except (TypeError, ValueError):
            response.result = ListParametersResult()
        return response

    def _change(self, parameters: list[Parameter]) -> SetParametersResult:
        names = ", ".join(p.name for p in parameters)
        try:
            result = self.node.set_parameters_atomically(parameters)
        except ParameterNotDeclaredException:
            result = SetParametersResult(
                successful=False, reason=f"not declared: {names[:200]} (a node's parameters are fixed for the run)"
            )
        return self._refused_change(result, names)

    def _set(self, request: Any, response: Any) -> Any:
        if self._too_many("set_parameters", len(request.parameters)):
            response.results = [self._size_result(len(request.parameters))]
            return response
        response.results = [self._change([Parameter.from_parameter_msg(p)]) for p in request.parameters]
        return response

    def _set_atomically(self, request: Any, response: Any) -> Any:
        if self._too_many("set_parameters_atomically", len(request.parameters)):
            response.result = self._size_result(len(request.parameters))
            return response
        response.result = self._change([Parameter.from_parameter_msg(p) for p in request.parameters])
        return response

    def _size_result(self, count: int) -> SetParametersResult:
        return SetParametersResult(
            successful=False, reason=f"refused: {count} parameters in one request (at most {self.max_names})"
        )
