"""A rig's plant: its model, sensor models and fixed-step integration over control periods.

This is the fast in-process path (no DDS); `plant_sim` wraps the same object.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement
from pam_sim.models import PlantModel, build_model
from pam_sim.sensors import NormalStream, Sensor, SensorConfig, VelocityFilter


@dataclass(frozen=True, kw_only=True)
class SensorsConfig:
    """Sensor models of the rig (plant.sensors)."""

    position: SensorConfig = param(
        "the output channels' sensor (each channel unless overridden)", default=SensorConfig()
    )
    channels: dict[str, SensorConfig] = param("per output channel overrides of `position`, by name", default={})
    pressure: SensorConfig = param("chamber pressure transducers", default=SensorConfig())
    velocity_filter_s: float = param(
        "s; velocity is the measured position differentiated through a first-order filter of this"
        " time constant (0 = true velocity)",
        default=0.0,
        ge=0.0,
    )


@dataclass(frozen=True, kw_only=True)
class PlantCommon:
    """The rig-independent part of the `plant` section."""

    model: str = param("plant model name (an entry point of pam_rigs.plant_models)")
    seed: int = param("seed of every sensor noise generator", default=0, ge=0)
    sensors: SensorsConfig = param("sensor models", default=SensorsConfig())
    params: dict[str, Any] = param("model parameters (the model's own schema)")


class Plant:
    """Model + sensors, advanced one control period at a time with a fixed fine step."""

    def __init__(self, plant_section: Mapping[str, Any] | None, period_s: float, integration_step_s: float) -> None:
        self.common = load_section(PlantCommon, plant_section, "plant")
        self.model: PlantModel = build_model(plant_section)
        self.period_s = period_s
        self.substeps = round(period_s / integration_step_s)
        if self.substeps < 1:
            raise ConfigError("rig.timing.integration_step_s", "longer than the control period")
        self.dt = period_s / self.substeps
        rng = NormalStream(np.random.default_rng(self.common.seed))  # one stream, drawn in channel order
        n_out, n_ch = len(self.model.outputs), len(self.model.chambers)
        sensors = self.common.sensors
        unknown = sorted(set(sensors.channels) - set(self.model.outputs))
        if unknown:
            raise ConfigError(
                f"plant.sensors.channels.{unknown[0]}", f"is not an output ({', '.join(self.model.outputs)})"
            )
        self._position_sensors = [
            Sensor(sensors.channels.get(name, sensors.position), rng) for name in self.model.outputs
        ]
        self._pressure_sensors = [Sensor(self.common.sensors.pressure, rng) for _ in range(n_ch)]
        self.state = self.model.initial_state()
        tau = sensors.velocity_filter_s
        self._velocity_filter = VelocityFilter(n_out, period_s, tau) if tau > 0.0 else None  # None: true velocity
        # per tick: the bound `measure` of each channel, and the model's own fine-step loop if it has one
        self._position_measures = [sensor.measure for sensor in self._position_sensors]
        self._pressure_measures = [sensor.measure for sensor in self._pressure_sensors]
        self._model_advance = getattr(self.model, "advance", None)
        # optional: (positions, velocities, efforts, pressures) as lists, = measured_outputs + chamber_pressures
        self._measured_floats = getattr(self.model, "measured_floats", None)

    def check_chambers(self, rig_chambers: tuple[str, ...]) -> None:
        """The rig file's `rig.chambers` must be the model's (one regulator channel per chamber): a
        model, or its kernel, reads only its own chambers' commands and would drop the rest."""
        model = self.model.chambers
        if len(rig_chambers) != len(model):
            raise ConfigError(
                "rig.chambers",
                f"has {len(rig_chambers)} entries; plant model {self.common.model}"
                f" has {len(model)} ({', '.join(model)})",
            )

    def check_rig(self, rig: RigConfig) -> None:
        """`check_chambers`, and the rig's plausible output range `rig.limits.output_min/max` inside the
        range where the model holds (its optional `output_range()`): a limit the model can never reach
        (or only past its validity) is a wrong number, e.g. a contraction beyond the muscle's largest.
        Likewise the rig's highest pressure inside what the model's data cover (`pressure_covered()`)."""
        self.check_chambers(rig.chambers)
        limits = rig.limits
        covered = getattr(self.model, "pressure_covered", None)
        if covered is not None:
            key, highest_pa = covered()
            if limits.pressure_max_pa > highest_pa:
                raise ConfigError(
                    f"plant.params.{key}",
                    f"ends at {highest_pa:g} Pa, below rig.limits.pressure_max_pa {limits.pressure_max_pa:g}: the "
                    "model would be held flat over the rest of the rig's pressures (a table in bar?)",
                )
        valid = getattr(self.model, "output_range", None)
        if valid is None:
            return
        for i, (low, high) in enumerate(valid()):
            name = self.model.outputs[i]
            if i < len(limits.output_max) and limits.output_max[i] > high:
                raise ConfigError(
                    f"rig.limits.output_max[{i}]",
                    f"{limits.output_max[i]:g} is above where plant model {self.common.model} holds for "
                    f"{name}: at most {high:.6g} (from plant.params)",
                )
            if i < len(limits.output_min) and limits.output_min[i] < low:
                raise ConfigError(
                    f"rig.limits.output_min[{i}]",
                    f"{limits.output_min[i]:g} is below where plant model {self.common.model} holds for "
                    f"{name}: at least {low:.6g} (from plant.params)",
                )

    def advance(self, command_pa: np.ndarray) -> None:
        """Integrate one control period with the regulator commands held (zero-order hold)."""
        command = np.asarray(command_pa, dtype=float)
        fast = self._model_advance  # a model may loop its fine steps itself
        if fast is not None:
            self.state = fast(self.state, command, self.dt, self.substeps)
            return
        state = self.state
        for _ in range(self.substeps):
            state = self.model.step(state, command, self.dt)
        self.state = state

    def measure(self) -> Measurement:
        """Sensor readings of the current state."""
        floats = self._measured_floats
        if floats is not None:
            position, velocity, effort, pressures = floats(self.state)
        else:
            position, velocity, effort = (np.asarray(a).tolist() for a in self.model.measured_outputs(self.state))
            pressures = np.asarray(self.model.chamber_pressures(self.state)).tolist()
        measured = [measure(v) for measure, v in zip(self._position_measures, position, strict=True)]
        if self._velocity_filter is not None:
            velocity = self._velocity_filter.update_floats(measured)
        pressure = [measure(p) for measure, p in zip(self._pressure_measures, pressures, strict=True)]
        # np.asarray(list, dtype=float): a new array, the same as np.array(list, dtype=float) in 0.3 us
        # instead of 0.5 (numpy 2.4); four per tick
        asarray = np.asarray
        return Measurement(
            asarray(measured, dtype=float),
            asarray(velocity, dtype=float),
            asarray(effort, dtype=float),
            asarray(pressure, dtype=float),
        )
