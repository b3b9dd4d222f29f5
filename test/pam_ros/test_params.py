"""`pam_ros.params` and `pam_ros.param_service` on a real rclpy node, in-process: every parameter
read-only, undeclared names refused, requests over the bound refused before any lookup."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_ros.param_service import MAX_NAMES, SERVICE_NAMES
from pam_ros.params import freeze_parameters, node_kwargs, node_parameters, parameter, parameter_service


@pytest.fixture
def node(ros_context: Context) -> Iterator[Node]:
    overrides = [
        Parameter("rig.limits.pressure_max_pa", value=6e5),
        Parameter("selector.active", value="pid"),
        Parameter("use_sim_time", value=True),
    ]
    made = Node("frozen", context=ros_context, parameter_overrides=overrides, **node_kwargs())
    yield made
    made.destroy_node()


def set_one(node: Node, name: str, value: object) -> tuple[bool, str]:
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    result = parameter_service(node)._set(request, SetParameters.Response()).results
    assert len(result) == 1
    return result[0].successful, result[0].reason


def test_every_override_is_read_only_and_read_back(node: Node) -> None:
    nested = node_parameters(node)
    assert nested["rig"] == {"limits": {"pressure_max_pa": 6e5}} and nested["selector"] == {"active": "pid"}
    for name in ("rig.limits.pressure_max_pa", "selector.active", "use_sim_time"):
        assert node.describe_parameter(name).read_only, name
    assert node.get_parameter("use_sim_time").value is True and node.get_clock().ros_time_is_active


def test_changes_and_new_names_are_refused_and_counted(node: Node) -> None:
    service = parameter_service(node)
    assert set_one(node, "rig.limits.pressure_max_pa", 5e6) == (
        False,
        "Trying to set a read-only parameter: rig.limits.pressure_max_pa.",
    )
    assert set_one(node, "use_sim_time", False)[0] is False
    assert set_one(node, "brand_new_param", 1.0) == (
        False,
        "not declared: brand_new_param (a node's parameters are fixed for the run)",
    )
    assert node.get_parameter("rig.limits.pressure_max_pa").value == 6e5 and not node.has_parameter("brand_new_param")
    assert node.get_clock().ros_time_is_active  # use_sim_time unchanged
    assert service.refused == 3 and service.too_large == 0


def test_a_later_run_level_parameter_is_declared_read_only_with_its_default(node: Node) -> None:
    assert parameter(node, "executor", "split") == "split"
    assert parameter(node, "selector.active", "ghost") == "pid"  # an override wins over the default
    assert node.describe_parameter("executor").read_only
    assert set_one(node, "executor", "events")[0] is False


def test_the_services_have_rclpys_names_and_refuse_requests_over_the_bound(node: Node) -> None:
    service = parameter_service(node)
    assert freeze_parameters(node) is service  # once per node
    assert sorted(s.srv_name for s in service.services) == sorted(f"frozen/{n}" for n in SERVICE_NAMES)
    within = service._get(GetParameters.Request(names=["selector.active"] * MAX_NAMES), GetParameters.Response())
    assert len(within.values) == MAX_NAMES and within.values[0].string_value == "pid"
    over = GetParameters.Request(names=["selector.active"] * (MAX_NAMES + 1))
    assert service._get(over, GetParameters.Response()).values == []
    described = service._describe(DescribeParameters.Request(names=["x"] * 200_000), DescribeParameters.Response())
    assert described.descriptors == []
    listed = service._list(ListParameters.Request(prefixes=["rig"] * (MAX_NAMES + 1)), ListParameters.Response())
    assert listed.result.names == []
    many = [Parameter("selector.active", value="ghost").to_parameter_msg()] * (MAX_NAMES + 1)
    results = service._set(SetParameters.Request(parameters=many), SetParameters.Response()).results
    assert [(r.successful, r.reason) for r in results] == [
        (False, f"refused: {MAX_NAMES + 1} parameters in one request (at most {MAX_NAMES})")
    ]
    assert service.too_large == 4 and service.refused == 4 and service.too_frequent == 0
    # below the bound an undeclared name makes the whole answer empty, as rclpy's service does
    assert service._get(GetParameters.Request(names=["selector.active", "x"]), GetParameters.Response()).values == []


def test_requests_over_the_rate_are_refused_until_the_bucket_refills(node: Node) -> None:
    from pam_ros.param_service import BoundedParameterService

    freeze_parameters(node)  # the overrides declared
    now = [100.0]
    service = BoundedParameterService(node, requests_per_s=5.0, clock=lambda: now[0])
    for made in service.services:  # a second set of the same names: its callbacks are called directly
        node.destroy_service(made)

    def get() -> int:
        return len(service._get(GetParameters.Request(names=["selector.active"]), GetParameters.Response()).values)

    assert [get() for _ in range(7)] == [1] * 5 + [0, 0]  # a burst of 5, then refused at once
    now[0] += 0.2  # one token back
    assert [get(), get()] == [1, 0]
    now[0] += 10.0  # full again, not more than full
    assert [get() for _ in range(6)] == [1] * 5 + [0]
    assert service.too_frequent == 4 and service.too_large == 0 and service.refused == 4


def test_a_node_frozen_without_services_has_none(ros_context: Context) -> None:
    """The realtime loop's nodes: parameters read-only, served by another process."""
    made = Node("unserved", context=ros_context, parameter_overrides=[Parameter("a", value=1.0)], **node_kwargs())
    try:
        assert freeze_parameters(made, serve=False) is None and freeze_parameters(made) is None
        assert made.describe_parameter("a").read_only
        assert not [s.srv_name for s in made.services if "parameter" in s.srv_name]  # (lifecycle / type: none)
        with pytest.raises(ValueError, match="served by another process"):
            parameter_service(made)
    finally:
        made.destroy_node()
