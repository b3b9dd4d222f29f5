"""The start-up barrier opens only when every watched endpoint is matched and every role of the
run said graph_ready; while it waits, its report names what is missing. Real rclpy, in-process,
with the endpoints a role gets from the contract (`role_endpoints`)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from rclpy.executors import SingleThreadedExecutor

from pam_interfaces import topics
from pam_ros import barrier as barrier_module
from pam_ros.barrier import GraphBarrier
from pam_ros.endpoints import published_by, role_endpoints, subscribed_by

NS = "/t"
ROLES = ["plant", "regulator"]  # the plant's edges to the regulator: state (1 reader), applied (1 writer)


def spin_for(executor: SingleThreadedExecutor, seconds: float, until: Callable[[], bool] = lambda: False) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if until():
            return True
    return until()


def noop(*_args: object) -> None:
    """A subscription callback that drops the message (these tests count matches, not data)."""


def test_role_endpoints_follow_the_contract(make_node) -> None:
    node = make_node("regulator")
    endpoints = role_endpoints(
        node, "regulator", NS, {t.name: noop for t in subscribed_by("regulator", lockstep=True)}, lockstep=True
    )
    assert sorted(endpoints.publishers) == sorted([topics.APPLIED, topics.ACTIVE_CONTROLLER])
    assert sorted(endpoints.subscriptions) == sorted(
        [topics.STATE, topics.SETPOINT, topics.SELECT_CONTROLLER, topics.EMERGENCY_STOP]
    )
    assert endpoints.publishers[topics.APPLIED].topic_name == "/t/pressure/applied"
    latched = endpoints.publishers[topics.ACTIVE_CONTROLLER].qos_profile
    assert (latched.depth, latched.durability.name) == (1, "TRANSIENT_LOCAL")
    assert endpoints.subscriptions[topics.STATE].qos_profile.depth == 1000
    assert len(endpoints.all()) == 6
    assert [t.name for t in published_by("plant")] == [topics.CLOCK, topics.STATE, topics.MEASURED]
    unserved = (
        r"\['emergency_stop', 'pressure/setpoint', 'select_controller'\] per topics.GRAPH \(lockstep\): no callback"
    )
    with pytest.raises(ValueError, match=unserved):
        role_endpoints(node, "regulator", NS, {topics.STATE: noop}, lockstep=True)
    with pytest.raises(ValueError, match=r"does not subscribe to \['reference'\]"):
        role_endpoints(node, "plant", NS, {topics.APPLIED: noop, topics.REFERENCE: noop}, lockstep=True)


@pytest.mark.slow
def test_opens_only_when_matched_and_every_role_is_ready(make_node, ros_context, monkeypatch, capfd) -> None:
    monkeypatch.setattr(barrier_module, "REPORT_PERIOD_S", 0.2)
    executor = SingleThreadedExecutor(context=ros_context)
    plant = make_node("plant", graph__roles=ROLES)
    plant_endpoints = role_endpoints(plant, "plant", NS, {topics.APPLIED: noop}, lockstep=True)
    opened: list[float] = []
    announced: list[float] = []
    barrier = GraphBarrier(
        plant,
        "plant",
        NS,
        lockstep=True,
        before_announce=lambda: announced.append(time.monotonic()),
        on_ready=lambda: opened.append(time.monotonic()),
    )
    barrier.watch(plant_endpoints)
    executor.add_node(plant)

    # 1. alone: its reader of pressure/applied has no writer, its state writer no reader
    spin_for(executor, 0.5)
    assert barrier.missing() == ["state: 0/1 subscribers", "pressure/applied: 0/1 publishers"]
    assert barrier.waiting() == ["plant", "regulator"]
    assert (announced, opened) == ([], [])
    report = capfd.readouterr().err
    assert "still connecting: missing ['state: 0/1 subscribers', 'pressure/applied: 0/1 publishers']" in report
    assert "waiting for roles ['plant', 'regulator']" in report

    # 2. the regulator's endpoints exist: the plant is matched and announces, but waits for the regulator
    regulator = make_node("regulator", graph__roles=ROLES)
    regulator_endpoints = role_endpoints(
        regulator, "regulator", NS, {t.name: noop for t in subscribed_by("regulator", lockstep=True)}, lockstep=True
    )
    assert spin_for(executor, 5.0, lambda: bool(announced))
    assert barrier.missing() == []
    spin_for(executor, 0.5)
    assert barrier.waiting() == ["regulator"]
    assert opened == []
    assert "waiting for roles ['regulator']" in capfd.readouterr().err

    # 3. the regulator's own barrier matches and says graph_ready: the plant's opens, once
    other = GraphBarrier(regulator, "regulator", NS, lockstep=True)
    other.watch(regulator_endpoints)
    executor.add_node(regulator)
    assert spin_for(executor, 5.0, lambda: bool(opened))
    spin_for(executor, 0.2)
    assert len(opened) == 1 and len(announced) == 1
    assert opened[0] >= announced[0]
    assert barrier.waiting() == [] and other.waiting() == []
    executor.shutdown()


def test_in_realtime_the_regulator_reads_no_state_and_the_plant_does_not_wait_for_it(make_node, ros_context) -> None:
    """The contract (`topics.GRAPH`): the regulator reads `state` in lockstep only (its clock there).
    In realtime it gets no `state` subscription, refuses a callback for one, and the plant's barrier
    wants no reader of `state` from it: with the regulator's realtime endpoints up, the plant matches
    (in lockstep the same endpoints leave it waiting for a `state` reader)."""
    assert [t.name for t in subscribed_by("regulator", lockstep=False)] == [
        topics.SETPOINT,
        topics.SELECT_CONTROLLER,
        topics.EMERGENCY_STOP,
    ]
    assert topics.STATE in [t.name for t in subscribed_by("regulator", lockstep=True)]
    roles = ("plant", "regulator", "reference", "controller", "recorder")
    assert topics.expected_subscribers(topics.STATE, roles, lockstep=True) == 4
    assert topics.expected_subscribers(topics.STATE, roles, lockstep=False) == 3
    assert topics.expected_subscribers(topics.SETPOINT, roles, lockstep=False) == 2  # nothing else changes
    node = make_node("regulator")
    with pytest.raises(ValueError, match=r"does not subscribe to \['state'\] per topics.GRAPH \(realtime\)"):
        role_endpoints(
            node, "regulator", NS, {t.name: noop for t in subscribed_by("regulator", lockstep=True)}, lockstep=False
        )

    executor = SingleThreadedExecutor(context=ros_context)
    plant = make_node("plant", graph__roles=ROLES)
    realtime = GraphBarrier(plant, "plant", NS, lockstep=False)
    lockstep = GraphBarrier(plant, "plant", NS, lockstep=True)
    for barrier in (realtime, lockstep):
        barrier.watch(role_endpoints(plant, "plant", NS, {topics.APPLIED: noop}, lockstep=False))
    executor.add_node(plant)
    assert realtime.missing() == ["pressure/applied: 0/1 publishers"]  # no state reader wanted
    regulator_endpoints = role_endpoints(
        node, "regulator", NS, {t.name: noop for t in subscribed_by("regulator", lockstep=False)}, lockstep=False
    )
    assert topics.STATE not in regulator_endpoints.subscriptions
    assert spin_for(executor, 5.0, realtime.matched)
    spin_for(executor, 0.3)
    assert realtime.missing() == []
    assert lockstep.missing() == ["state: 0/1 subscribers"]
    executor.shutdown()
