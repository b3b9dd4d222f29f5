"""A bag's channels as arrays on the plant ticks, and an in-process writer of such bags.

`load_recording` reads every output channel (not only the main one, as `runs.load_run`
does) and the pressures of a rosbag2/MCAP directory written by `pam-run` (either time
mode) or by any other writer with the contract topics and types. Topics are aligned on
the `state` stamps as `runs.Aligned` does: exact in lockstep, latest-at-or-before in
realtime; in realtime the replay's input for period k is the applied pressure that had
arrived by the next state (arrival order, as the plant node applies it). What the replay
cannot use is refused (RecordingError, one line): another message type, NaN or infinite values,
messages without one value per channel, duplicate or backward stamps, another rig's period,
missing lockstep ticks.
`write_inprocess_bag` writes a `pam_loop.inprocess` run with the recorder's topics, types,
QoS, serialisation and log times (header stamps), for tests and offline studies that need a
bag without starting a graph.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import messages, topics
from pam_tools.bags.bag import BagWriter, qos_profiles, read_topics
from pam_tools.bags.runs import Aligned

INPUTS = ("applied", "measured")
INPUT_TOPICS = {"applied": topics.APPLIED, "measured": topics.MEASURED}


class RecordingError(ValueError):
    """A bag cannot serve the calibration; the message names the bag and what is missing."""


@dataclass
class Recording:
    """One bag on its plant ticks: t_s[k], outputs[k, j] (SI), pressures[k, i] (Pa)."""

    bag: Path
    t_s: np.ndarray
    outputs: np.ndarray  # measured position of every state channel
    velocities: np.ndarray  # their measured rates (NaN where a message has none)
    output_names: list[str]
    chambers: list[str]
    applied_pa: np.ndarray  # NaN where the bag has no applied pressure for a tick
    measured_pa: np.ndarray  # NaN where the bag has no measured pressure for a tick
    realtime: bool = False  # log times are arrival times (a realtime run)
    warnings: list[str] = field(default_factory=list)  # what the fit report repeats (realtime timing)

    def inputs(self, kind: str) -> np.ndarray:
        """The pressures that drive a replay: the regulator's applied or the measured chamber pressure."""
        return self.applied_pa if kind == "applied" else self.measured_pa

    @property
    def ticks(self) -> int:
        return len(self.t_s)


def load_recording(
    bag: str | Path,
    namespace: str,
    output_names: tuple[str, ...],
    chambers: tuple[str, ...],
    need: tuple[str, ...] = ("applied",),
    min_ticks: int = 50,
    period_s: float | None = None,
) -> Recording:
    """Read `bag` for the rig with these outputs and chambers; `need` lists the pressure topics the
    caller needs (`applied`, `measured`). Raises RecordingError naming the missing topic, a channel
    mismatch, a malformed or non-finite message, duplicate or backward state stamps, stamps off the
    rig's control period `period_s` (when given: another rig or rate, missing ticks), or a too-short bag."""
    bag = Path(bag)
    names = {k: topics.resolve(namespace, k) for k in (topics.STATE, topics.APPLIED, topics.MEASURED)}
    data = _read_contract_topics(bag, names, need)
    state_series = data[names[topics.STATE]]
    where = f"{bag}: {names[topics.STATE]}"
    states, state_log_ns = state_series.messages, list(state_series.times_ns)
    recorded_names = list(states[0].name)
    if recorded_names != list(output_names):
        raise RecordingError(f"{where} channels {recorded_names} are not the rig's outputs {list(output_names)}")
    _check_states(states, list(output_names), where)
    if len(states) < min_ticks:
        raise RecordingError(f"{bag}: too short, {len(states)} state messages (the fit needs at least {min_ticks})")
    stamps = [messages.stamp_ns(s.header.stamp) for s in states]
    realtime = state_log_ns != stamps  # lockstep recorders log the header stamp, realtime ones the arrival
    warnings = _check_stamps(np.array(stamps, dtype=np.int64), period_s, realtime, where)
    pressures = {
        kind: _efforts_at(
            Aligned(data[names[INPUT_TOPICS[kind]]].messages if data.get(names[INPUT_TOPICS[kind]]) else []),
            stamps,
            list(chambers),
            f"{bag}: {names[INPUT_TOPICS[kind]]}",
            kind in need,
        )
        for kind in INPUTS
    }
    applied_series = data.get(names[topics.APPLIED])
    if realtime and applied_series and applied_series.messages and "applied" in need:
        pressures["applied"] = _applied_as_received(applied_series, state_log_ns, pressures["applied"])
    width = len(output_names)
    return Recording(
        bag=bag,
        t_s=(np.array(stamps) - stamps[0]) / messages.NS_PER_S,
        outputs=np.array([list(s.position) for s in states], dtype=float),
        velocities=np.array(
            [list(m.velocity) if len(m.velocity) == width else [np.nan] * width for m in states], dtype=float
        ),
        output_names=recorded_names,
        chambers=list(chambers),
        applied_pa=pressures["applied"],
        measured_pa=pressures["measured"],
        realtime=realtime,
        warnings=warnings,
    )


def _read_contract_topics(bag: Path, names: Mapping[str, str], need: tuple[str, ...]) -> dict[str, Any]:
    """The bag's state, applied and measured series (resolved names in `names`): the state and every
    needed pressure topic present, every one of them JointState; else RecordingError."""
    if not (bag / "metadata.yaml").is_file() and not list(bag.glob("*.mcap")):
        raise RecordingError(f"{bag}: not a rosbag2 directory (no metadata.yaml, no .mcap)")
    try:
        data = read_topics(bag, list(names.values()))
    except Exception as err:  # rosbags raises its own error types for unreadable storage
        raise RecordingError(f"{bag}: cannot read the bag ({type(err).__name__}: {err})") from None
    if not data.get(names[topics.STATE]) or not data[names[topics.STATE]].messages:
        raise RecordingError(
            f"{bag}: no messages on {names[topics.STATE]} (sensor_msgs/JointState), which the fit compares with"
        )
    for kind in need:
        topic = names[INPUT_TOPICS[kind]]
        if not data.get(topic) or not data[topic].messages:
            raise RecordingError(
                f"{bag}: no messages on {topic} (sensor_msgs/JointState), which the fit needs ({kind} chamber pressure)"
            )
    for topic, series in data.items():
        kind = getattr(series.messages[0], "__msgtype__", "?") if series.messages else topics.JOINT_STATE
        if kind != topics.JOINT_STATE:
            raise RecordingError(f"{bag}: {topic} is {kind}, not {topics.JOINT_STATE}")
    return data


def _at(stamp_ns: int, first_ns: int) -> str:
    return f"t = {(stamp_ns - first_ns) / messages.NS_PER_S:.3f} s"


def _check_states(states: list[Any], output_names: list[str], where: str) -> None:
    """Every state message names the rig's outputs and carries one finite position per output."""
    first = messages.stamp_ns(states[0].header.stamp)
    bad = [s for s in states if list(s.name) != output_names or len(s.position) != len(output_names)]
    if bad:
        raise RecordingError(
            f"{where}: {len(bad)} message(s) do not carry one position per channel {output_names} "
            f"(first at {_at(messages.stamp_ns(bad[0].header.stamp), first)})"
        )
    nonfinite = [s for s in states if not np.all(np.isfinite(np.asarray(s.position, dtype=float)))]
    if nonfinite:
        raise RecordingError(
            f"{where}: {len(nonfinite)} message(s) with a NaN or infinite position "
            f"(first at {_at(messages.stamp_ns(nonfinite[0].header.stamp), first)}); a sensor fault, not data to fit"
        )


def _check_stamps(stamps: np.ndarray, period_s: float | None, realtime: bool, where: str) -> list[str]:
    """State stamps in arrival order rise strictly; on the rig's period (lockstep: every tick, exactly).

    A realtime plant stamps wall time: its timer jitters and skips overrun periods, which the stamps
    cannot tell from dropped messages, so only the median spacing is refused there; long intervals
    are returned as a warning (the replay counts one period per state message)."""
    steps = np.diff(stamps)
    for test, what in ((steps == 0, "duplicate"), (steps < 0, "backward")):
        if test.any():
            k = int(np.argmax(test)) + 1
            raise RecordingError(
                f"{where}: {int(test.sum())} {what} stamp(s) "
                f"(first at message {k}, {_at(int(stamps[k]), int(stamps[0]))})"
            )
    if period_s is None or len(steps) == 0:
        return []
    period_ns = period_s * messages.NS_PER_S
    median = float(np.median(steps))
    if abs(median - period_ns) > 0.05 * period_ns:
        raise RecordingError(
            f"{where}: stamps {median / 1e6:.4g} ms apart, the rig's control period is {period_ns / 1e6:.4g} ms "
            "(a bag of another rig or rate?)"
        )
    off = np.abs(steps - period_ns) > 1e3  # 1 us: lockstep stamps are k x period
    if not realtime and off.any():
        k = int(np.argmax(off))
        missing = int(np.sum(np.round(steps[off] / period_ns) - 1))
        raise RecordingError(
            f"{where}: {int(off.sum())} gap(s) in the lockstep ticks, {missing} tick(s) missing (first after "
            f"{_at(int(stamps[k]), int(stamps[0]))}); the replay needs every tick"
        )
    long = steps > 1.5 * period_ns
    if realtime and long.any():
        k = int(np.argmax(long))
        return [
            f"{where}: {int(long.sum())} of {len(steps)} intervals longer than 1.5 periods (longest "
            f"{steps.max() / 1e6:.4g} ms, first after {_at(int(stamps[k]), int(stamps[0]))}): timer overruns or "
            "dropped messages, which the stamps cannot tell apart; the replay counts one period per state message"
        ]
    return []


def _effort(msg: Any, chambers: list[str], where: str, finite: bool) -> np.ndarray:
    values = np.asarray(msg.effort, dtype=float)
    stamp_s = messages.stamp_ns(msg.header.stamp) / messages.NS_PER_S
    if list(msg.name) != chambers or values.shape != (len(chambers),):
        raise RecordingError(
            f"{where}: a message at stamp {stamp_s:.3f} s names {list(msg.name)} with {values.size} "
            f"effort value(s), not one per chamber {chambers}"
        )
    if finite and not np.all(np.isfinite(values)):
        raise RecordingError(f"{where}: a NaN or infinite pressure at stamp {stamp_s:.3f} s")
    return values


def _applied_as_received(series: Any, state_log_ns: list[int], by_stamp: np.ndarray) -> np.ndarray:
    """Realtime: the applied pressure the plant held over period k is the latest one that had arrived
    when it ticked k + 1, whatever its stamp (a late command is applied one period late). The bag's
    arrival (log) times stand for the plant's: the latest applied logged before state k + 1 was."""
    pairs = sorted(zip(series.times_ns, series.messages, strict=True), key=lambda p: p[0])
    log_ns = np.array([p[0] for p in pairs], dtype=np.int64)
    rows = by_stamp.copy()
    for k in range(len(state_log_ns) - 1):
        i = int(np.searchsorted(log_ns, state_log_ns[k + 1], side="right")) - 1
        if i >= 0:
            rows[k] = np.asarray(pairs[i][1].effort, dtype=float)  # checked by _efforts_at
    return rows


def _efforts_at(table: Aligned, stamps: list[int], chambers: list[str], where: str, needed: bool) -> np.ndarray:
    """Per state stamp the latest pressure at or before it; every message checked (finite where `needed`)."""
    if table.items and list(table.items[0].name) != chambers:
        raise RecordingError(f"{where} names {list(table.items[0].name)} are not the rig's chambers {chambers}")
    values = [_effort(msg, chambers, where, needed) for msg in table.items]
    rows = np.full((len(stamps), len(chambers)), np.nan)
    for k, stamp in enumerate(stamps):
        i = int(np.searchsorted(table.stamps, stamp, side="right")) - 1
        if i >= 0:
            rows[k] = values[i]
    return rows


def write_inprocess_bag(
    directory: str | Path,
    parameters: Mapping[str, Any],
    result: Any,
    controller: str,
    scenario: str,
    compression: str = "zstd",
) -> Path:
    """Write `result` (a `pam_loop.inprocess.RunResult`) as the recorder would have recorded it in lockstep.

    Same topic names and types, QoS metadata, CDR encoding (rosbags' serializer, byte-identical to
    the DDS wire bytes of the contract's JointState, JointTrajectory and Clock messages; checked
    on a `pam-run` bag) and log time = header stamp; the reference of tick k is stamped t_k like
    the reference node's. What a graph bag has and this has not: /diagnostics, and the state's
    effort (RunResult does not keep it: zeros here). custom_data holds the rig parameters,
    controller and scenario, with `writer: pam_tools.calibrate.recording`.
    """
    from pam_interfaces.rig import rig_section

    rig = rig_section(parameters)
    custom = {
        "rig_parameters_json": json.dumps(dict(parameters)),
        "controller": controller,
        "scenario": scenario,
        "mode": "lockstep",
        "writer": "pam_tools.calibrate.recording",
    }
    bag = _LockstepBag(BagWriter(Path(directory), compression, custom_data=custom), rig.namespace)
    bag.writer.add_metadata("pam_rigs.run", custom)
    for entry in topics.GRAPH:
        bag.writer.add_topic(
            topics.resolve(rig.namespace, entry.name),
            entry.msg_type,
            qos_profiles(reliable=True, transient_local=entry.qos == "latched", depth=1000),
        )
    period_ns = round(rig.timing.period_s * messages.NS_PER_S)
    bag.put(topics.ACTIVE_CONTROLLER, 0, bag.types[topics.STRING](data=controller), topics.STRING)
    for k in range(len(result.t_s)):
        t_ns = k * period_ns
        if k % rig.timing.clock_every_ticks == 0:
            bag.put(topics.CLOCK, t_ns, bag.types[topics.CLOCK_TYPE](clock=bag.stamp(t_ns).stamp), topics.CLOCK_TYPE)
        bag.put_tick(t_ns, result, k, rig.outputs, rig.chambers, controller)
    bag.writer.close()
    return Path(directory)


class _LockstepBag:
    """The recorder's messages of one lockstep tick, serialised as CDR with the log time = header stamp."""

    def __init__(self, writer: BagWriter, namespace: str) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.writer = writer
        self.namespace = namespace
        self.store = get_typestore(Stores.ROS2_KILTED)
        self.types = self.store.types

    def put(self, topic: str, t_ns: int, msg: Any, msg_type: str) -> None:
        self.writer.write(topics.resolve(self.namespace, topic), t_ns, bytes(self.store.serialize_cdr(msg, msg_type)))

    def stamp(self, t_ns: int, frame: str = "") -> Any:
        time = self.types["builtin_interfaces/msg/Time"](
            sec=t_ns // messages.NS_PER_S, nanosec=t_ns % messages.NS_PER_S
        )
        return self.types["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def joint_state(
        self, t_ns: int, names: tuple[str, ...], position: Any, velocity: Any, effort: Any, frame: str = ""
    ) -> Any:
        return self.types[topics.JOINT_STATE](
            header=self.stamp(t_ns, frame),
            name=list(names),
            position=np.asarray(position, dtype=np.float64),
            velocity=np.asarray(velocity, dtype=np.float64),
            effort=np.asarray(effort, dtype=np.float64),
        )

    def put_tick(
        self,
        t_ns: int,
        result: Any,
        k: int,
        outputs: tuple[str, ...],
        chambers: tuple[str, ...],
        controller: str,
    ) -> None:
        """Tick k of `result`: state, measured pressure, reference, setpoint and applied pressure at t_ns."""
        zeros, empty = np.zeros(len(outputs)), np.zeros(0)
        joint_state = self.joint_state
        self.put(
            topics.STATE,
            t_ns,
            joint_state(t_ns, outputs, result.position[k], result.velocity[k], zeros),
            topics.JOINT_STATE,
        )
        self.put(
            topics.MEASURED, t_ns, joint_state(t_ns, chambers, empty, empty, result.pressure_pa[k]), topics.JOINT_STATE
        )
        point = self.types["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.asarray(result.reference[k], dtype=np.float64),
            velocities=zeros.copy(),
            accelerations=zeros.copy(),
            effort=np.zeros(0),
            time_from_start=self.types["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        )
        self.put(
            topics.REFERENCE,
            t_ns,
            self.types[topics.TRAJECTORY](header=self.stamp(t_ns), joint_names=list(outputs), points=[point]),
            topics.TRAJECTORY,
        )
        self.put(
            topics.SETPOINT,
            t_ns,
            joint_state(t_ns, chambers, empty, empty, result.setpoint_pa[k], controller),
            topics.JOINT_STATE,
        )
        self.put(
            topics.APPLIED,
            t_ns,
            joint_state(t_ns, chambers, empty, empty, result.applied_pa[k], controller),
            topics.JOINT_STATE,
        )
