"""The regulator's operator side without a graph: which stop holds a reset off, and what the services answer
(the same for the regulator node and the loop's; test_attacks, test_loop_graph and test_rig_side call them
over DDS)."""

from __future__ import annotations

from rclpy.topic_endpoint_info import TopicEndpointInfo
from std_srvs.srv import Trigger

from pam_control.regulator_services import (
    Answer,
    StopHolds,
    node_names,
    reset_answer,
    respond,
    stop_answer,
    unconfirmed,
)

WHO = "/pam/live"
LATCHED = "emergency stop (emergency_stop topic, t=1.230 s)"


def test_a_topic_stop_holds_until_false_and_every_true_stops_again() -> None:
    holds = StopHolds()
    assert holds.on_topic(False) is None  # nothing held: a false is nothing
    assert [holds.on_topic(True), holds.on_topic(True)] == ["stop", "stop"]
    assert holds.refuse_reset(WHO, LATCHED) == Answer(
        False,
        f"refused: emergency_stop is still held (publish false on emergency_stop first); latched: {LATCHED}; "
        f"emergency_stop publishers: {WHO}",
    )
    assert holds.on_topic(False) == "released" and holds.on_topic(False) is None
    assert holds.refuse_reset(WHO, LATCHED) is None


def test_a_service_stop_holds_until_release_stop_and_a_bare_reset_is_refused() -> None:
    holds = StopHolds()
    assert holds.release() == Answer(False, "no service stop was held")
    holds.on_service_stop()
    refused = holds.refuse_reset("none", LATCHED)
    assert refused is not None and not refused.success
    assert "the service stop is still held (call regulator/release_stop first)" in refused.message
    assert holds.release() == Answer(True, "service stop released; regulator/reset may now clear it")
    assert holds.release().success is False  # released once
    assert holds.refuse_reset("none", LATCHED) is None


def test_with_both_stops_held_the_topic_is_named_first_and_each_needs_its_release() -> None:
    holds = StopHolds()
    holds.on_service_stop()
    holds.on_topic(True)
    first = holds.refuse_reset(WHO, LATCHED)
    assert first is not None and "emergency_stop is still held" in first.message
    holds.on_topic(False)
    second = holds.refuse_reset(WHO, LATCHED)
    assert second is not None and "the service stop is still held" in second.message
    holds.release()
    assert holds.refuse_reset(WHO, LATCHED) is None


def test_answers_of_reset_stop_and_an_unconfirmed_command() -> None:
    assert reset_answer(LATCHED, WHO) == Answer(True, f"cleared: {LATCHED}; emergency_stop publishers: {WHO}")
    assert reset_answer(None, WHO) == reset_answer("", WHO) == Answer(True, "nothing was latched")
    assert stop_answer([0.0, 0.0], "written to the plant by the loop") == Answer(
        True,
        "safe pressure [0.0, 0.0] Pa written to the plant by the loop, held until regulator/release_stop, "
        "then latched until regulator/reset",
    )
    assert stop_answer([0.0], "applied", "acknowledged by 2 subscribers of pressure/applied").message.endswith(
        "latched until regulator/reset; acknowledged by 2 subscribers of pressure/applied"
    )
    assert unconfirmed("reset", 0.5) == Answer(False, "reset queued; the loop did not confirm it within 0.5 s")


def test_node_names_and_the_response() -> None:
    endpoints = [
        TopicEndpointInfo(node_name="live", node_namespace="/pam/"),
        TopicEndpointInfo(node_name="operator", node_namespace="/"),
        TopicEndpointInfo(node_name="live", node_namespace="/pam"),  # a second endpoint of the same node
    ]
    assert node_names(endpoints) == "/operator, /pam/live"
    assert node_names([]) == "none"
    response = respond(Trigger.Response(), Answer(True, "nothing was latched"))
    assert (response.success, response.message) == (True, "nothing was latched")
