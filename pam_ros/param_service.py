"""A node's parameter services with a bound on each request: rclpy's six, served here.

rclpy's `ParameterService` (`rclpy/parameter_service.py`) answers a request of any size in the
node's executor, one Python lookup per name (tens of seconds for 200,000 names, the node's other
callbacks waiting meanwhile: docs/explanation/security.md). These are the same six services (same names, types
and QoS), each refusing at once a request naming more than `MAX_NAMES` parameters (or prefixes), or
coming when the node's parameter services have already taken `REQUESTS_PER_S` requests in the last
second (a token bucket, `REQUESTS_PER_S` deep): an empty answer (get, describe, types, list) or one
failed `SetParametersResult` naming why (set), and a throttled log line. Otherwise they answer as
rclpy's do. Every refusal, of a request or of a change (read-only or undeclared: `pam_ros.params`
declares every parameter read-only), is counted (`refused`).

So the node's own work on parameter requests is at most `REQUESTS_PER_S` x `MAX_NAMES` lookups a
second. What the bound cannot cover: each request is still received, deserialized and converted to
Python by the RMW and rclpy before its callback runs (~0.1 s of the process's GIL per 200,000 names
on the 2-core box), under the node lock of `pam_ros.data_loop`; `bench/param_flood.py` measures
the whole, and docs/explanation/security.md says how a lab keeps strays off the domain.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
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

# names (or parameters, or prefixes) per request; a shipped rig has at most 170 parameters per node
# (164 + the run-level ones), so `ros2 param dump` (every name in one get_parameters) stays inside
MAX_NAMES = 256
# requests a second to all six services of a node; ros2 param get/set/describe/dump take 1-2 each
REQUESTS_PER_S = 20.0
SERVICE_NAMES = (
    "describe_parameters",
    "get_parameters",
    "get_parameter_types",
    "list_parameters",
    "set_parameters",
    "set_parameters_atomically",
)


class BoundedParameterService:
    """rclpy's parameter services for `node`, with at most `max_names` names per request and
    `requests_per_s` requests a second."""

    def __init__(
        self,
        node: Node,
        max_names: int = MAX_NAMES,
        served_as: str | None = None,
        requests_per_s: float = REQUESTS_PER_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """`served_as`: the node whose parameters these are, when it is another (`pam_loop.param_host`)."""
        self._node = weakref.ref(node)
        self.max_names = max_names
        self.requests_per_s = requests_per_s
        self._clock = clock
        self._tokens = requests_per_s
        self._filled_s = clock()
        self.refused = 0  # requests refused (size, rate), and parameter changes refused
        self.too_large = 0  # of those, requests refused for their size
        self.too_frequent = 0  # of those, requests over the rate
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

    def _refuse(self, service: str, count: int) -> bool:
        """True (counted, logged) if a request naming `count` parameters is over the size or rate bound."""
        now = self._clock()
        self._tokens = min(self.requests_per_s, self._tokens + (now - self._filled_s) * self.requests_per_s)
        self._filled_s = now
        if count > self.max_names:
            self.refused += 1
            self.too_large += 1
            self._log.error(
                f"{service} too large", f"refused {service} naming {count} parameters (at most {self.max_names})"
            )
            return True
        if self._tokens < 1.0:
            self.refused += 1
            self.too_frequent += 1
            self._log.error(
                "too frequent", f"refused {service}: over {self.requests_per_s:g} parameter requests per second"
            )
            return True
        self._tokens -= 1.0
        return False

    def _refused_change(self, result: SetParametersResult, names: str) -> SetParametersResult:
        if not result.successful:
            self.refused += 1
            self._log.error("set_parameters", f"refused set_parameters ({names[:200]}): {result.reason}")
        return result

    def _describe(self, request: Any, response: Any) -> Any:
        if self._refuse("describe_parameters", len(request.names)):
            return response
        node = self.node
        try:
            response.descriptors = [node.describe_parameter(name) for name in request.names]
        except ParameterNotDeclaredException:
            response.descriptors = []  # as rclpy's: nothing if one name is not declared
        return response

    def _get(self, request: Any, response: Any) -> Any:
        if self._refuse("get_parameters", len(request.names)):
            return response
        node = self.node
        try:
            response.values = [node.get_parameter(name).get_parameter_value() for name in request.names]
        except (ParameterNotDeclaredException, ParameterUninitializedException):
            response.values = []
        return response

    def _types(self, request: Any, response: Any) -> Any:
        if self._refuse("get_parameter_types", len(request.names)):
            return response
        node = self.node
        try:
            response.types = [node.get_parameter_type(name) for name in request.names]
        except ParameterNotDeclaredException:
            response.types = []
        return response

    def _list(self, request: Any, response: Any) -> Any:
        if self._refuse("list_parameters", len(request.prefixes)):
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
        if self._refuse("set_parameters", len(request.parameters)):
            response.results = [self._size_result(len(request.parameters))]
            return response
        response.results = [self._change([Parameter.from_parameter_msg(p)]) for p in request.parameters]
        return response

    def _set_atomically(self, request: Any, response: Any) -> Any:
        if self._refuse("set_parameters_atomically", len(request.parameters)):
            response.result = self._size_result(len(request.parameters))
            return response
        response.result = self._change([Parameter.from_parameter_msg(p) for p in request.parameters])
        return response

    def _size_result(self, count: int) -> SetParametersResult:
        reason = (
            f"refused: {count} parameters in one request (at most {self.max_names})"
            if count > self.max_names
            else f"refused: over {self.requests_per_s:g} parameter requests per second"
        )
        return SetParametersResult(successful=False, reason=reason)
