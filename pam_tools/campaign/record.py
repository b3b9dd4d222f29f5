"""Re-run one campaign row and keep it as a `pam-run` run directory (bag, metrics, plot).

The bag is written with the recorder's `BagWriter` and the graph's topics, message types
and QoS profiles, stamped and logged at sim time as a lockstep `pam-run` records them, so
`pam-analyze`, `pam-bag`, `pam-replay` and Foxglove open it like any other run.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import messages, topics
from pam_interfaces.rig import rig_section
from pam_loop.inprocess import Tick
from pam_tools.bags.bag import BagWriter, qos_profiles
from pam_tools.bags.runs import load_run, run_metrics, write_report
from pam_tools.campaign.expand import RunSpec, run_parameters
from pam_tools.campaign.run import metrics_row, simulate


class _TickRecorder:
    """Serialises each tick's messages into the bag, as the graph's nodes would publish them.

    CDR comes from rosbags' typestore (rclpy's serialize_message returns trailing bytes
    past the message here, which strict readers refuse).
    """

    def __init__(self, writer: BagWriter, parameters: Mapping[str, Any]) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_KILTED)
        self.writer = writer
        self.rig = rig_section(parameters)
        for entry in topics.GRAPH:
            writer.add_topic(
                topics.resolve(self.rig.namespace, entry.name),
                entry.msg_type,
                qos_profiles(
                    reliable=True, transient_local=entry.qos == "latched", depth=1 if entry.qos == "latched" else 1000
                ),
            )

    def _type(self, name: str) -> Any:
        return self.store.types[name]

    def _header(self, t_ns: int, frame_id: str = "") -> Any:
        stamp = self._type("builtin_interfaces/msg/Time")(
            sec=t_ns // messages.NS_PER_S, nanosec=t_ns % messages.NS_PER_S
        )
        return self._type("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)

    def _joint_state(
        self,
        t_ns: int,
        names: Sequence[str],
        frame_id: str = "",
        position: Any = (),
        velocity: Any = (),
        effort: Any = (),
    ) -> Any:
        return self._type(topics.JOINT_STATE)(
            header=self._header(t_ns, frame_id),
            name=list(names),
            position=np.asarray(position, dtype=float),
            velocity=np.asarray(velocity, dtype=float),
            effort=np.asarray(effort, dtype=float),
        )

    def _write(self, topic: str, t_ns: int, msg: Any) -> None:
        name = topics.resolve(self.rig.namespace, topic)
        self.writer.write(name, t_ns, bytes(self.store.serialize_cdr(msg, self.writer.topics[name].msg_type)))

    def __call__(self, tick: Tick) -> None:
        rig, t = self.rig, tick.t_ns
        if tick.k == 0:
            self._write(topics.ACTIVE_CONTROLLER, t, self._type(topics.STRING)(data=tick.active))
        if tick.k % rig.timing.clock_every_ticks == 0:
            self._write(topics.CLOCK, t, self._type(topics.CLOCK_TYPE)(clock=self._header(t).stamp))
        m, ref = tick.measurement, tick.reference
        self._write(topics.STATE, t, self._joint_state(t, rig.outputs, "", m.position, m.velocity, m.effort))
        self._write(topics.MEASURED, t, self._joint_state(t, rig.chambers, effort=m.pressure_pa))
        point = self._type("trajectory_msgs/msg/JointTrajectoryPoint")(
            positions=np.asarray(ref.position, dtype=float),
            velocities=np.asarray(ref.velocity, dtype=float),
            accelerations=np.asarray(ref.acceleration, dtype=float),
            effort=np.zeros(0),
            time_from_start=self._type("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
        )
        self._write(
            topics.REFERENCE,
            t,
            self._type(topics.TRAJECTORY)(header=self._header(t), joint_names=list(rig.outputs), points=[point]),
        )
        for name, setpoint in tick.setpoints.items():
            self._write(topics.SETPOINT, t, self._joint_state(t, rig.chambers, name, effort=setpoint))
        self._write(topics.APPLIED, t, self._joint_state(t, rig.chambers, tick.source, effort=tick.applied_pa))


def record_run(run: RunSpec, rig_parameters: Mapping[str, Any], out: Path, campaign_file: str) -> dict[str, Any]:
    """Simulate `run` again, writing `out`/bag, metrics.json/.md, plot.png, context.json; its metrics row."""
    out.mkdir(parents=True, exist_ok=True)
    context = {
        "campaign_file": campaign_file,
        "run_id": run.run_id,
        "rig_file": run.rig_file,
        "controller": run.controller,
        "scenario": run.scenario,
        "duration_s": str(run.duration_s),
        "mode": "lockstep",
        "engine": "in-process (pam_loop.inprocess)",
        "overrides_json": json.dumps(run.overrides, sort_keys=True),
        "seed": str(run.noise_seed if run.noise_seed is not None else rig_parameters.get("plant", {}).get("seed", 0)),
    }
    params = run_parameters(rig_parameters, run)
    writer = BagWriter(out / "bag", "zstd", custom_data={**context, "rig_parameters_json": json.dumps(params)})
    try:
        writer.add_metadata("pam_rigs.run", writer.custom_data)
        _, result = simulate(run, rig_parameters, on_tick=_TickRecorder(writer, params))
    finally:
        writer.close()
    (out / "context.json").write_text(json.dumps(context, indent=2))
    recorded = load_run(out / "bag", rig_section(params).namespace)
    write_report(recorded, run_metrics(recorded), out, f"{run.run_id} (simulation, campaign re-run)")
    return metrics_row(params, result)
