"""What the live Foxglove view serves and accepts, as plain data (no rclpy, no server).

`pam_tools.live.node` (the node) adapts this to ROS topics and the foxglove-sdk WebSocket server:
- every contract topic (`pam_interfaces.topics.GRAPH`) is forwarded as it arrives, raw CDR with
  its ros2msg schema (the schemas the recorder's MCAP embeds), so Foxglove decodes it and the
  node never deserialises the hot-path messages;
- `<ns>/live/signals` (JSON, rate-limited): output vs reference and the pressures in the rig's
  display units (mm, deg, N, bar), for the layout's plots;
- `<ns>/live/diagnostics` (JSON): the latest /diagnostics values of each node as numbers
  (regulator counters, latency, compute time), for plots and indicators;
- operator actions: messages a client publishes on `select_controller` and `emergency_stop`
  of the run's namespace only, checked here before anything reaches the rig.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pam_interfaces import topics
from pam_interfaces.display_units import PRESSURE, display_unit

SIGNALS = "live/signals"
DIAGNOSTICS = "live/diagnostics"
SIGNALS_SCHEMA = "pam_rigs.LiveSignals"
DIAGNOSTICS_SCHEMA = "pam_rigs.LiveDiagnostics"
OPERATOR_TOPICS = {topics.SELECT_CONTROLLER: topics.STRING, topics.EMERGENCY_STOP: topics.BOOL}


class OperatorError(ValueError):
    """An operator message the live view refuses: what was wrong, in one line."""


@dataclass(frozen=True)
class ForwardedTopic:
    """One contract topic as a Foxglove channel: absolute name, ROS type, whether it has a header stamp."""

    name: str
    msg_type: str
    stamped: bool


STAMPED_TYPES = {topics.JOINT_STATE, topics.TRAJECTORY, topics.DIAGNOSTIC_ARRAY, topics.CLOCK_TYPE}


def forwarded_topics(namespace: str) -> list[ForwardedTopic]:
    """Every topic of the graph contract, resolved in the rig namespace."""
    return [
        ForwardedTopic(topics.resolve(namespace, t.name), t.msg_type, t.msg_type in STAMPED_TYPES) for t in topics.GRAPH
    ]


def signals_schema(outputs: Sequence[str], chambers: Sequence[str]) -> dict[str, Any]:
    """JSON schema of `<ns>/live/signals` for this rig's channels (Foxglove lists the fields from it)."""
    number = {"type": "number"}
    output_fields = {
        name: {
            "type": "object",
            "description": f"{name} in {display_unit(name).unit}",
            "properties": {"value": number, "reference": number, "error": number},
        }
        for name in outputs
    }
    pressure_fields = {
        name: {
            "type": "object",
            "description": f"{name} in {PRESSURE.unit}",
            "properties": {"setpoint": number, "applied": number, "measured": number},
        }
        for name in chambers
    }
    return {
        "type": "object",
        "title": SIGNALS_SCHEMA,
        "properties": {
            "t_s": number,
            "outputs": {"type": "object", "properties": output_fields},
            "pressures_bar": {"type": "object", "properties": pressure_fields},
            "units": {"type": "object", "properties": {name: {"type": "string"} for name in outputs}},
            "source": {"type": "string"},
        },
    }


def diagnostics_schema() -> dict[str, Any]:
    """JSON schema of `<ns>/live/diagnostics`: one object per reporting node (by status name)."""
    return {
        "type": "object",
        "title": DIAGNOSTICS_SCHEMA,
        "additionalProperties": {
            "type": "object",
            "properties": {"level": {"type": "number"}, "message": {"type": "string"}},
            "additionalProperties": {"type": ["number", "string"]},
        },
    }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None  # JSON has no NaN


def signals_message(
    t_s: float,
    outputs: Sequence[str],
    position: Sequence[float],
    reference: Sequence[float] | None,
    chambers: Sequence[str],
    setpoint_pa: Sequence[float] | None,
    applied_pa: Sequence[float] | None,
    measured_pa: Sequence[float] | None,
    source: str,
) -> dict[str, Any]:
    """One `<ns>/live/signals` message: SI arrays (as the topics carry them) -> display units.

    A missing array (no message of that topic yet) or a missing element gives null fields.
    """

    def at(values: Sequence[float] | None, i: int) -> float:
        return float(values[i]) if values is not None and i < len(values) else math.nan

    out = {}
    for i, name in enumerate(outputs):
        unit = display_unit(name)
        value, ref = unit.show(at(position, i)), unit.show(at(reference, i))
        out[name] = {
            "value": _finite_or_none(value),
            "reference": _finite_or_none(ref),
            "error": _finite_or_none(ref - value),
        }
    pressures = {
        name: {
            "setpoint": _finite_or_none(PRESSURE.show(at(setpoint_pa, i))),
            "applied": _finite_or_none(PRESSURE.show(at(applied_pa, i))),
            "measured": _finite_or_none(PRESSURE.show(at(measured_pa, i))),
        }
        for i, name in enumerate(chambers)
    }
    return {
        "t_s": t_s,
        "outputs": out,
        "pressures_bar": pressures,
        "units": {name: display_unit(name).unit for name in outputs},
        "source": source,
    }


def diagnostic_values(level: int, message: str, values: Iterable[tuple[str, str]]) -> dict[str, Any]:
    """A DiagnosticStatus as a JSON object: numbers where a value reads as a finite number."""
    entry: dict[str, Any] = {"level": level, "message": message}
    for key, text in values:
        try:
            number = float(text)
        except ValueError:
            entry[key] = text
            continue
        entry[key] = number if math.isfinite(number) else text
    return entry


def validate_selection(text: str, controllers: Iterable[str]) -> str:
    """A `select_controller` request (`name` or `name@t`) checked against the rig's controller blocks."""
    known = sorted(controllers)
    name, at, when = text.partition("@")
    if name not in known:
        raise OperatorError(f"select_controller: {name!r} is not a controller of this rig ({', '.join(known)})")
    if at:
        try:
            t_s = float(when)
        except ValueError:
            raise OperatorError(f"select_controller: {text!r}: time after '@' is not a number") from None
        if not (math.isfinite(t_s) and t_s >= 0.0):
            raise OperatorError(f"select_controller: {text!r}: time must be finite and >= 0 s")
    return text


def operator_topic(namespace: str, advertised: str) -> str:
    """The contract topic (`select_controller`, `emergency_stop`) a client-advertised channel names.

    Only the run's own namespace: `/pam/select_controller` with namespace `/pam`, or the relative
    `select_controller`; anything else is refused.
    """
    for topic in OPERATOR_TOPICS:
        if advertised in (topic, topics.resolve(namespace, topic)):
            return topic
    allowed = ", ".join(topics.resolve(namespace, t) for t in OPERATOR_TOPICS)
    raise OperatorError(f"client channel {advertised!r}: only {allowed} accept operator messages")


def decode_json_payload(topic: str, data: bytes) -> Any:
    """The `data` field of a JSON-encoded std_msgs String / Bool a client published."""
    try:
        message = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise OperatorError(f"{topic}: payload is not JSON") from None
    if not isinstance(message, Mapping) or "data" not in message:
        raise OperatorError(f'{topic}: expected {{"data": ...}}')
    return message["data"]


def operator_value(topic: str, value: Any, controllers: Iterable[str]) -> str | bool:
    """The checked payload of an operator message: a selection string, or the e-stop flag."""
    if topic == topics.SELECT_CONTROLLER:
        if not isinstance(value, str):
            raise OperatorError("select_controller: data must be a string")
        return validate_selection(value, controllers)
    if not isinstance(value, bool):
        raise OperatorError("emergency_stop: data must be true or false")
    return value


class RateLimiter:
    """At most `rate_hz` events per second (wall), evenly: `ready()` says whether one may go now."""

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate must be > 0 Hz, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._next = -math.inf

    def ready(self) -> bool:
        now = self._clock()
        if now < self._next:
            return False
        self._next = max(self._next, now) + self.period_s
        return True


def live_port(text: str) -> int:
    """`--live PORT` / `--port`: a TCP port, 0 for any free one (argparse type: a bad one is one usage line)."""
    import argparse

    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port must be a number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0-65535, got {port}")
    return port
