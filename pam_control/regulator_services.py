"""The regulator's operator side as a policy (pure, no rclpy): which stop holds a reset off, and what
the services answer.

Two stops hold a reset off until they are released: a `true` on the `emergency_stop` topic (released by
`false` there) and the `regulator/emergency_stop` service (released by `regulator/release_stop`, so a
bare reset, from anyone on the domain, leaves a service stop in force). `regulator/reset` clears the
latched safe pressure only once neither is held; its answer says what it cleared and who publishes on
`emergency_stop`. The regulator node (`pam_control.regulator_node`) and the loop's
(`pam_loop.nodes.LoopRegulatorNode`) keep one `StopHolds` each and answer with these texts; they differ
only in how a stop or a reset reaches the regulator (a direct call; a command of the loop's next tick).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, Protocol, TypeVar

HELD_UNTIL = "held until regulator/release_stop, then latched until regulator/reset"


@dataclass(frozen=True)
class Answer:
    """A std_srvs/Trigger response's content."""

    success: bool
    message: str


class _Response(Protocol):
    success: bool
    message: str


R = TypeVar("R", bound=_Response)


def respond(response: R, answer: Answer) -> R:
    """`response` (a Trigger.Response) filled with `answer`."""
    response.success = answer.success
    response.message = answer.message
    return response


class _Endpoint(Protocol):
    node_namespace: str
    node_name: str


def node_names(endpoints: Iterable[_Endpoint]) -> str:
    """The nodes behind `endpoints` (rclpy's TopicEndpointInfo) as `ns/name, ...`, sorted; `none` if none."""
    return ", ".join(sorted({f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in endpoints})) or "none"


@dataclass
class StopHolds:
    """The stops not yet released, which a reset must not clear."""

    topic: bool = False  # a `true` on emergency_stop not yet followed by `false`
    service: bool = False  # a regulator/emergency_stop not yet followed by regulator/release_stop

    def on_topic(self, stop: bool) -> Literal["stop", "released"] | None:
        """A Bool on `emergency_stop`: `stop` for true (every one stops again), `released` for the false that
        ends a held topic stop, None for a false with none held."""
        if stop:
            self.topic = True
            return "stop"
        if self.topic:
            self.topic = False
            return "released"
        return None

    def on_service_stop(self) -> None:
        """`regulator/emergency_stop` was called: held until `regulator/release_stop`."""
        self.service = True

    def release(self) -> Answer:
        """`regulator/release_stop`: a reset may clear the service stop now (the safe pressure stays latched
        until it does); unsuccessful if none was held."""
        held, self.service = self.service, False
        if held:
            return Answer(True, "service stop released; regulator/reset may now clear it")
        return Answer(False, "no service stop was held")

    def refuse_reset(self, publishers: str, latched: str | None) -> Answer | None:
        """The refusal of `regulator/reset` while a stop is held (None: the reset may go ahead). `publishers`:
        who publishes on `emergency_stop` (`node_names`); `latched`: what the regulator holds latched."""
        if self.topic:
            held, release = "emergency_stop", "publish false on emergency_stop"
        elif self.service:
            held, release = "the service stop", "call regulator/release_stop"
        else:
            return None
        return Answer(
            False,
            f"refused: {held} is still held ({release} first); latched: {latched}; "
            f"emergency_stop publishers: {publishers}",
        )


def reset_answer(cleared: str | None, publishers: str) -> Answer:
    """`regulator/reset` went ahead and cleared `cleared` (what was latched; None or '' if nothing)."""
    if cleared:
        return Answer(True, f"cleared: {cleared}; emergency_stop publishers: {publishers}")
    return Answer(True, "nothing was latched")


def stop_answer(applied_pa: list[float], done: str, detail: str = "") -> Answer:
    """`regulator/emergency_stop` took effect: the safe pressure `applied_pa` [Pa] `done` (how it reached
    the plant), held and latched; `detail`: what else the caller knows (who acknowledged it)."""
    message = f"safe pressure {applied_pa} Pa {done}, {HELD_UNTIL}"
    return Answer(True, f"{message}; {detail}" if detail else message)


def unconfirmed(what: str, wait_s: float) -> Answer:
    """The loop did not confirm `what` within `wait_s` (it is queued for its next tick)."""
    return Answer(False, f"{what} queued; the loop did not confirm it within {wait_s} s")
