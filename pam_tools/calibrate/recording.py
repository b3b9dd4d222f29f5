"""A bag's channels as arrays on the plant ticks, and an in-process writer of such bags.

`load_recording` reads every output channel (not only the main one, as `runs.load_run`
does) and the pressures of a rosbag2/MCAP directory written by `pam-run` (either time
mode) or by any other writer with the contract topics and types. Topics are aligned on
the `state` stamps as `runs.Aligned` does: exact in lockstep, latest-at-or-before in
realtime; in realtime the replay's input for period k is the applied pressure that had
arrived by the next state (arrival order, as the plant node applies it).
`write_inprocess_bag` writes a `pam_tools.inprocess` run with the recorder's topics, types,
QoS, serialisation and log times (header stamps), for tests and offline studies that need a
bag without starting a graph.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import messages, topics
from pam_tools.bag import BagWriter, qos_profiles, read_topics
from pam_tools.runs import Aligned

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
) -> Recording:
    """Read `bag` for the rig with these outputs and chambers; `need` lists the pressure topics the
    caller needs (`applied`, `measured`). Raises RecordingError naming the missing topic, a channel
    mismatch, or a too-short bag."""
    bag = Path(bag)
    if not (bag / "metadata.yaml").is_file() and not list(bag.glob("*.mcap")):
        raise RecordingError(f"{bag}: not a rosbag2 directory (no metadata.yaml, no .mcap)")
    names = {k: topics.resolve(namespace, k) for k in (topics.STATE, topics.APPLIED, topics.MEASURED)}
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
    state_series = data[names[topics.STATE]]
    order = sorted(
        range(len(state_series.messages)), key=lambda i: messages.stamp_ns(state_series.messages[i].header.stamp)
    )
    states = [state_series.messages[i] for i in order]
    state_log_ns = [state_series.times_ns[i] for i in order]
    recorded_names = list(states[0].name)
    if recorded_names != list(output_names):
        raise RecordingError(
            f"{bag}: {names[topics.STATE]} channels {recorded_names} are not the rig's outputs {list(output_names)}"
        )
    if len(states) < min_ticks:
        raise RecordingError(f"{bag}: too short, {len(states)} state messages (the fit needs at least {min_ticks})")
    stamps = [messages.stamp_ns(s.header.stamp) for s in states]
    pressures = {}
    for kind in INPUTS:
        series = data.get(names[INPUT_TOPICS[kind]])
        pressures[kind] = _efforts_at(
            Aligned(series.messages if series else []), stamps, list(chambers), f"{bag}: {names[INPUT_TOPICS[kind]]}"
        )
    realtime = state_log_ns != stamps  # lockstep recorders log the header stamp, realtime ones the arrival
    applied_series = data.get(names[topics.APPLIED])
    if realtime and applied_series and applied_series.messages:
        pressures["applied"] = _applied_as_received(applied_series, state_log_ns, pressures["applied"])
    outputs = np.array([list(s.position) for s in states], dtype=float)
    if outputs.shape[1] != len(output_names):
        raise RecordingError(
            f"{bag}: {names[topics.STATE]} carries {outputs.shape[1]} positions for {len(output_names)} channels"
        )
    return Recording(
        bag=bag,
        t_s=(np.array(stamps) - stamps[0]) / messages.NS_PER_S,
        outputs=outputs,
        velocities=np.array(
            [
                list(m.velocity) if len(m.velocity) == len(output_names) else [np.nan] * len(output_names)
                for m in states
            ],
            dtype=float,
        ),
        output_names=recorded_names,
        chambers=list(chambers),
        applied_pa=pressures["applied"],
        measured_pa=pressures["measured"],
        realtime=realtime,
    )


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
            rows[k] = np.asarray(pairs[i][1].effort, dtype=float)
    return rows


def _efforts_at(table: Aligned, stamps: list[int], chambers: list[str], where: str) -> np.ndarray:
    rows = np.full((len(stamps), len(chambers)), np.nan)
    if table.items and list(table.items[0].name) != chambers:
        raise RecordingError(f"{where} names {list(table.items[0].name)} are not the rig's chambers {chambers}")
    for k, stamp in enumerate(stamps):
        msg = table.at(stamp)
        if msg is not None:
            rows[k] = np.asarray(msg.effort, dtype=float)
    return rows


def write_inprocess_bag(
    directory: str | Path,
    parameters: Mapping[str, Any],
    result: Any,
    controller: str,
    scenario: str,
    compression: str = "zstd",
) -> Path:
    """Write `result` (a `pam_tools.inprocess.RunResult`) as the recorder would have recorded it in lockstep.

    Same topic names and types, QoS metadata, CDR encoding (rosbags' serializer, byte-identical to
    the DDS wire bytes of the contract's JointState, JointTrajectory and Clock messages; checked
    on a `pam-run` bag) and log time = header stamp; the reference of tick k is stamped t_k like
    the reference node's. What a graph bag has and this has not: /diagnostics, and the state's
    effort (RunResult does not keep it: zeros here). custom_data holds the rig parameters,
    controller and scenario, with `writer: pam_tools.calibrate.recording`.
    """
    from rosbags.typesys import Stores, get_typestore

    from pam_interfaces.rig import rig_section

    store = get_typestore(Stores.ROS2_KILTED)
    types = store.types
    rig = rig_section(parameters)
    custom = {
        "rig_parameters_json": json.dumps(dict(parameters)),
        "controller": controller,
        "scenario": scenario,
        "mode": "lockstep",
        "writer": "pam_tools.calibrate.recording",
    }
    writer = BagWriter(Path(directory), compression, custom_data=custom)
    writer.add_metadata("pam_rigs.run", custom)
    for entry in topics.GRAPH:
        writer.add_topic(
            topics.resolve(rig.namespace, entry.name),
            entry.msg_type,
            qos_profiles(reliable=True, transient_local=entry.qos == "latched", depth=1000),
        )

    def put(topic: str, t_ns: int, msg: Any, msg_type: str) -> None:
        writer.write(topics.resolve(rig.namespace, topic), t_ns, bytes(store.serialize_cdr(msg, msg_type)))

    def stamp(t_ns: int, frame: str = "") -> Any:
        time = types["builtin_interfaces/msg/Time"](sec=t_ns // messages.NS_PER_S, nanosec=t_ns % messages.NS_PER_S)
        return types["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def joint_state(
        t_ns: int, names: tuple[str, ...], position: Any, velocity: Any, effort: Any, frame: str = ""
    ) -> Any:
        return types[topics.JOINT_STATE](
            header=stamp(t_ns, frame),
            name=list(names),
            position=np.asarray(position, dtype=np.float64),
            velocity=np.asarray(velocity, dtype=np.float64),
            effort=np.asarray(effort, dtype=np.float64),
        )

    period_ns = round(rig.timing.period_s * messages.NS_PER_S)
    zeros, empty = np.zeros(len(rig.outputs)), np.zeros(0)
    put(topics.ACTIVE_CONTROLLER, 0, types[topics.STRING](data=controller), topics.STRING)
    for k in range(len(result.t_s)):
        t_ns = k * period_ns
        if k % rig.timing.clock_every_ticks == 0:
            put(topics.CLOCK, t_ns, types[topics.CLOCK_TYPE](clock=stamp(t_ns).stamp), topics.CLOCK_TYPE)
        put(
            topics.STATE,
            t_ns,
            joint_state(t_ns, rig.outputs, result.position[k], result.velocity[k], zeros),
            topics.JOINT_STATE,
        )
        put(
            topics.MEASURED,
            t_ns,
            joint_state(t_ns, rig.chambers, empty, empty, result.pressure_pa[k]),
            topics.JOINT_STATE,
        )
        point = types["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.asarray(result.reference[k], dtype=np.float64),
            velocities=zeros.copy(),
            accelerations=zeros.copy(),
            effort=np.zeros(0),
            time_from_start=types["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        )
        put(
            topics.REFERENCE,
            t_ns,
            types[topics.TRAJECTORY](header=stamp(t_ns), joint_names=list(rig.outputs), points=[point]),
            topics.TRAJECTORY,
        )
        put(
            topics.SETPOINT,
            t_ns,
            joint_state(t_ns, rig.chambers, empty, empty, result.setpoint_pa[k], controller),
            topics.JOINT_STATE,
        )
        put(
            topics.APPLIED,
            t_ns,
            joint_state(t_ns, rig.chambers, empty, empty, result.applied_pa[k], controller),
            topics.JOINT_STATE,
        )
    writer.close()
    return Path(directory)
