"""Volts <-> SI for one rig, the start-up self-check and the run-time input checks (pure)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pam_hw.channels import DaqConfig
from pam_interfaces.config import ConfigError
from pam_interfaces.signals import Measurement
from pam_sim.sensors import VelocityFilter


class DaqSelfCheckError(RuntimeError):
    """A channel failed the start-up self-check; the message names it."""


class DaqInputError(RuntimeError):
    """A reading is NaN, out of its plausible band or stuck; the message names the channel."""


class DaqBridge:
    """Maps a rig's channels: readings -> Measurement, pressures -> volts (clamped), safe volts."""

    def __init__(
        self,
        config: DaqConfig,
        outputs: Sequence[str],
        chambers: Sequence[str],
        safe_pressure_pa: float,
        period_s: float,
        velocity_filter_s: float = 0.0,
        *,
        pressure_min_pa: float,
        pressure_max_pa: float,
    ) -> None:
        self.config = config
        self.outputs, self.chambers = list(outputs), list(chambers)
        self.safe_pressure_pa = safe_pressure_pa
        self.pressure_min_pa, self.pressure_max_pa = pressure_min_pa, pressure_max_pa
        self.clamped = 0  # output pressures outside the rig's limits, clamped before the volts
        self.period_s = period_s
        self.velocity_filter_s = velocity_filter_s
        missing = [c for c in self.chambers if c not in config.analog_outputs]
        if missing:
            raise DaqSelfCheckError(f"daq.analog_outputs has no channel for chamber {missing[0]!r}")
        for name, channel in config.analog_inputs.items():
            limit = len(self.outputs) if channel.role == "output" else len(self.chambers)
            if channel.index >= limit:
                raise DaqSelfCheckError(f"daq.analog_inputs.{name}.index {channel.index} has no {channel.role}")
        self._last: dict[str, float] = {}
        self._same: dict[str, int] = {}
        if not velocity_filter_s >= 0.0:  # read raw from plant.sensors: the plant schema is not loaded on hardware
            raise ConfigError("plant.sensors.velocity_filter_s", f"must be >= 0 s, got {velocity_filter_s}")
        self._velocity = VelocityFilter(len(self.outputs), period_s, velocity_filter_s)

    def self_check(self, volts: dict[str, float], counts: dict[str, int]) -> None:
        """Every configured channel present, finite and inside its plausible band."""
        for name, channel in self.config.analog_inputs.items():
            if name not in volts:
                raise DaqSelfCheckError(f"channel {name} ({self.config.device}/{channel.physical}) is missing")
            value = channel.to_si(volts[name])
            if not math.isfinite(value) or not channel.plausible_min <= value <= channel.plausible_max:
                raise DaqSelfCheckError(
                    f"channel {name} ({self.config.device}/{channel.physical}) reads {value:.6g}, outside its "
                    f"plausible band [{channel.plausible_min}, {channel.plausible_max}]"
                )
        for name, encoder in self.config.encoder.items():
            if name not in counts:
                raise DaqSelfCheckError(f"encoder {name} ({self.config.device}/{encoder.physical}) is missing")

    def measurement(self, volts: dict[str, float], counts: dict[str, int]) -> Measurement:
        """SI measurement; raises DaqInputError on NaN, implausible or stuck inputs."""
        position = np.zeros(len(self.outputs))
        pressure = np.zeros(len(self.chambers))
        for name, channel in self.config.analog_inputs.items():
            value = channel.to_si(volts.get(name, math.nan))
            if not math.isfinite(value):
                raise DaqInputError(f"channel {name} reads NaN")
            if not channel.plausible_min <= value <= channel.plausible_max:
                raise DaqInputError(
                    f"channel {name} reads {value:.6g}, outside [{channel.plausible_min}, {channel.plausible_max}]"
                )
            self._check_stuck(name, volts[name])
            (position if channel.role == "output" else pressure)[channel.index] = value
        for name, encoder in self.config.encoder.items():
            position[encoder.output_index] = counts[name] * 2.0 * math.pi / encoder.counts_per_rev
        return Measurement(position, self._velocity.update(position), np.zeros(len(self.outputs)), pressure)

    def _check_stuck(self, name: str, volts: float) -> None:
        limit = self.config.stuck_periods
        if limit <= 0:
            return
        self._same[name] = self._same.get(name, 0) + 1 if self._last.get(name) == volts else 0
        self._last[name] = volts
        if self._same[name] >= limit:
            raise DaqInputError(f"channel {name} stuck at {volts} V for {limit} periods")

    def output_volts(self, pressures_pa: Sequence[float]) -> dict[str, float]:
        """Per-regulator volts: non-finite pressures become the safe pressure, every pressure is clamped
        to the rig's [pressure_min_pa, pressure_max_pa] (a bring-up cap holds here too), volts are clipped
        to each output's range."""
        volts = {}
        for chamber, pressure in zip(self.chambers, pressures_pa, strict=True):
            value = float(pressure) if math.isfinite(pressure) else self.safe_pressure_pa
            bounded = min(max(value, self.pressure_min_pa), self.pressure_max_pa)
            self.clamped += bounded != value
            volts[chamber] = self.config.analog_outputs[chamber].to_volts(bounded)
        return volts

    def safe_volts(self) -> dict[str, float]:
        return self.output_volts([self.safe_pressure_pa] * len(self.chambers))
