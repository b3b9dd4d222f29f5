"""The rig's model driven by a bag's recorded inputs, from the bag's initial state.

Per tick k (the order of `pam_loop.inprocess` and the plant node): the model's outputs at
t_k are compared with the recorded state k, then the model advances one control period with
the input of tick k held (zero-order hold), exactly as `pam_sim.plant.Plant` integrates it.

Inputs (`input_kind`):
- `applied` (default, what every model here takes): the regulator's applied pressure drives the
  model's own regulator dynamics (first-order lag, or the cylinder's second-order valve), so the
  simulated chamber pressure is compared with the measured one too.
- `measured`: the measured chamber pressure is imposed on the model's pressure state at each
  tick and held over the period (the regulator dynamics are bypassed and cannot be fitted).

Initial state: the model's rest state (`initial_state()`), which is what `pam-run` starts
from; when the bag's first sample is not at rest (within 4 sensor noise + resolution steps),
the model's position and pressure states are set from the first sample instead (per-model
layout below; models not listed start at rest).

The sensors' deterministic part is reproduced (transport delay in periods); noise and
quantisation are not (they are what the residual is made of).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.rig import RigConfig
from pam_sim.plant import Plant
from pam_tools.calibrate.recording import Recording, RecordingError


@dataclass(frozen=True)
class StateLayout:
    """Where a model's state vector holds the measured channels (None: derived, not a state)."""

    positions: tuple[int | None, ...]  # per output channel
    pressures: tuple[int, ...]  # per chamber
    pressure_rates: tuple[int, ...] = ()  # zeroed when the measured pressure is imposed
    velocities: tuple[int | None, ...] = ()  # per output channel; set at a restart (--restart-every)


LAYOUTS: dict[str, StateLayout] = {
    "single_pam": StateLayout((0,), (3,), velocities=(1,)),
    "horizontal_pam": StateLayout((0,), (3,), velocities=(1,)),
    "ankle": StateLayout((0,), (2, 3), velocities=(1,)),
    "dual_pam_arm": StateLayout((0, 1, None, None), (4, 5), velocities=(2, 3, None, None)),
    "cylinder_force": StateLayout((None, 3), (1,), (2,), velocities=(None, 4)),
}


@dataclass
class Simulated:
    """Model outputs on the recording's ticks: positions[k, j] (SI) and chamber pressures[k, i] (Pa)."""

    outputs: np.ndarray
    pressures: np.ndarray


def clean_inputs(recording: Recording, input_kind: str) -> np.ndarray:
    """The recorded inputs with gaps (ticks without a message) held from the tick before."""
    pressures = recording.inputs(input_kind).copy()
    valid = np.all(np.isfinite(pressures), axis=1)
    if not valid.any():
        raise RecordingError(f"{recording.bag}: no finite {input_kind} pressure on any tick")
    first = int(np.argmax(valid))
    pressures[:first] = pressures[first]
    for k in range(first + 1, len(pressures)):
        if not valid[k]:
            pressures[k] = pressures[k - 1]
    return pressures


def simulate(
    rig: RigConfig,
    plant_section: Mapping[str, Any],
    recording: Recording,
    input_kind: str = "applied",
    initial: str = "recorded",
    restart_every: int = 0,
) -> Simulated:
    """Replay `recording` through the model of `plant_section` (raises ConfigError for invalid parameters).

    `restart_every` > 0 ticks: multiple shooting without continuity constraints. Every that many
    ticks the model's measured states (positions, velocities, pressures) restart from the recorded
    ones, its hidden states (friction, valve rate) carry on. For rigs whose recorded run is
    sensitive to small parameter errors (the dual-PAM arm whips its elbow through more than a
    turn under LQR): a pure simulation then drifts far from the recording and the cost has many
    local minima; short shooting intervals keep it smooth. Recorded noise enters the restarts.
    """
    plant = Plant(plant_section, rig.timing.period_s, rig.timing.integration_step_s)
    layout = LAYOUTS.get(str(plant_section.get("model")))
    inputs = clean_inputs(recording, input_kind)
    plant.state = _initial_state(plant, layout, recording, inputs, initial)
    if input_kind == "measured" and layout is None:
        raise RecordingError(
            f"model {plant_section.get('model')!r} has no state layout: replay it with --input applied"
        )
    if restart_every and (layout is None or not layout.velocities):
        raise RecordingError(f"model {plant_section.get('model')!r} has no state layout: --restart-every needs one")
    outputs, pressures = _replay_ticks(plant, layout, recording, inputs, input_kind, restart_every)
    sensors = plant.common.sensors
    for j, name in enumerate(plant.model.outputs):
        outputs[:, j] = _delayed(outputs[:, j], sensors.channels.get(name, sensors.position).delay_periods)
    for i in range(pressures.shape[1]):
        pressures[:, i] = _delayed(pressures[:, i], sensors.pressure.delay_periods)
    return Simulated(outputs, pressures)


def _initial_state(
    plant: Plant, layout: StateLayout | None, recording: Recording, inputs: np.ndarray, initial: str
) -> np.ndarray:
    """The model's rest state, or with `initial` = recorded and a first sample not at rest, the
    positions and pressures of that sample (measured pressure if finite, else the first input)."""
    state = np.array(plant.model.initial_state(), dtype=float)
    if initial == "recorded" and layout is not None and not _at_rest(plant, state, recording):
        for j, index in enumerate(layout.positions):
            if index is not None:
                state[index] = recording.outputs[0, j]
        pressures0 = recording.measured_pa[0] if np.all(np.isfinite(recording.measured_pa[0])) else inputs[0]
        for i, index in enumerate(layout.pressures):
            state[index] = pressures0[i]
    return state


def _replay_ticks(
    plant: Plant,
    layout: StateLayout | None,
    recording: Recording,
    inputs: np.ndarray,
    input_kind: str,
    restart_every: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(outputs[k, j], chamber pressures[k, i]) of the model before its delays, tick by tick (module docstring)."""
    model = plant.model
    n = recording.ticks
    outputs = np.empty((n, len(model.outputs)))
    pressures = np.empty((n, len(model.chambers)))
    impose = input_kind == "measured"
    for k in range(n):
        if restart_every and k > 0 and k % restart_every == 0:
            assert layout is not None
            _restart(plant.state, layout, recording, k, input_kind)
        if impose:
            assert layout is not None
            for i, index in enumerate(layout.pressures):
                plant.state[index] = inputs[k, i]
            for index in layout.pressure_rates:
                plant.state[index] = 0.0
        outputs[k] = model.measured_outputs(plant.state)[0]
        pressures[k] = model.chamber_pressures(plant.state)
        if k < n - 1:
            plant.advance(inputs[k])
    return outputs, pressures


def _restart(state: np.ndarray, layout: StateLayout, recording: Recording, k: int, input_kind: str) -> None:
    """Measured states of tick k from the recording (positions, velocities where recorded, pressures)."""
    for j, index in enumerate(layout.positions):
        if index is not None:
            state[index] = recording.outputs[k, j]
    for j, index in enumerate(layout.velocities):
        if index is not None and np.isfinite(recording.velocities[k, j]):
            state[index] = recording.velocities[k, j]
    if np.all(np.isfinite(recording.measured_pa[k])):
        for i, index in enumerate(layout.pressures):
            state[index] = recording.measured_pa[k, i]


def _delayed(series: np.ndarray, periods: int) -> np.ndarray:
    """What `pam_sim.sensors.Sensor` reports with a transport delay: value k - d, the first value before."""
    if periods == 0:
        return series
    return np.concatenate((np.full(periods, series[0]), series[:-periods]))


def _at_rest(plant: Plant, rest_state: np.ndarray, recording: Recording) -> bool:
    """Whether the bag's first sample matches the model's rest outputs within the sensor models' tolerance."""
    sensors = plant.common.sensors
    rest_outputs = plant.model.measured_outputs(rest_state)[0]
    for j, name in enumerate(plant.model.outputs):
        config = sensors.channels.get(name, sensors.position)
        tolerance = 4.0 * (config.noise_std + config.resolution) + 1e-12
        if abs(recording.outputs[0, j] - rest_outputs[j]) > tolerance:
            return False
    first = recording.measured_pa[0]
    if np.all(np.isfinite(first)):
        tolerance = 4.0 * (sensors.pressure.noise_std + sensors.pressure.resolution) + 1e-6
        if np.any(np.abs(first - plant.model.chamber_pressures(rest_state)) > tolerance):
            return False
    return True
