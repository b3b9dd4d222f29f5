"""The rig YAML's `daq` section: device, channel map, calibrations, plausibility bands.

Channels are keyed by name (ROS parameter files cannot hold lists of mappings):

    daq:
      device: Dev1
      analog_inputs:
        contraction: {physical: ai0, role: output, index: 0, units_per_volt: 0.01, offset: 0.0, ...}
        muscle_pressure: {physical: ai1, role: pressure, index: 0, units_per_volt: 60000.0, ...}
      encoder:                                                               (optional)
        ankle_encoder: {physical: ctr0, counts_per_rev: 4096, output_index: 0}
      analog_outputs:
        muscle: {physical: ao0, pa_per_volt: 60000.0, offset_v: 0.0, min_v: 0.0, max_v: 10.0}
      watchdog: hardware                                                     (optional; default none)

The sample clock has no key of its own: it runs at `rig.timing.control_rate_hz`.

SI = units_per_volt * (V - offset_v_in) + offset. The Festo VPPM/MPPE default line is
0-10 V <-> 0-6 bar: 60000 Pa/V.
"""

from __future__ import annotations

from dataclasses import dataclass

from pam_interfaces.config import ConfigError, param


@dataclass(frozen=True, kw_only=True)
class AnalogInput:
    physical: str = param("channel on the device, e.g. ai0")
    role: str = param("output (a state channel) or pressure (a chamber)", choices=("output", "pressure"))
    index: int = param("which output or chamber it measures", ge=0)
    units_per_volt: float = param("SI units per volt of the linear calibration")
    offset_v: float = param("V; reading at zero", default=0.0)
    offset: float = param("SI; added after scaling", default=0.0)
    min_v: float = param("V; input range low", default=-10.0)
    max_v: float = param("V; input range high", default=10.0)
    terminal: str = param("terminal configuration", default="RSE", choices=("RSE", "NRSE", "DIFF", "DEFAULT"))
    plausible_min: float = param("SI; self-check band low")
    plausible_max: float = param("SI; self-check band high")

    def to_si(self, volts: float) -> float:
        return self.units_per_volt * (volts - self.offset_v) + self.offset

    def to_volts(self, value: float) -> float:
        return (value - self.offset) / self.units_per_volt + self.offset_v


@dataclass(frozen=True, kw_only=True)
class Encoder:
    physical: str = param("counter channel, e.g. ctr0")
    counts_per_rev: int = param("quadrature counts per revolution", gt=0)
    output_index: int = param("state channel it measures (rad)", default=0, ge=0)


@dataclass(frozen=True, kw_only=True)
class AnalogOutput:
    physical: str = param("channel on the device, e.g. ao0")
    pa_per_volt: float = param("Pa per volt of the regulator's input (Festo 0-10 V = 0-6 bar: 60000)", gt=0.0)
    offset_v: float = param("V at 0 Pa", default=0.0)
    min_v: float = param("V; never written below", default=0.0)
    max_v: float = param("V; never written above", default=10.0)

    def to_volts(self, pressure_pa: float) -> float:
        """Pa -> V, clipped to [min_v, max_v] (the last line of defence after the regulator)."""
        volts = pressure_pa / self.pa_per_volt + self.offset_v
        return min(max(volts, self.min_v), self.max_v)


@dataclass(frozen=True, kw_only=True)
class DaqConfig:
    """The `daq` section of a rig YAML."""

    backend: str = param(
        "nidaqmx (hardware) or fake (a simulated plant behind the same calls)",
        default="nidaqmx",
        choices=("nidaqmx", "fake"),
    )
    device: str = param("NI device name, e.g. Dev1", default="Dev1")
    grpc_server: str = param("NI gRPC Device Server host:port for a remote DAQ ('' = local)", default="")
    read_timeout_s: float = param("s; a read that takes longer fails safe", default=0.05, gt=0.0)
    stuck_periods: int = param("identical readings that mark a channel stuck (0 = off)", default=0, ge=0)
    watchdog: str = param(
        "hardware: a DAQmx watchdog timer task sets every analog output to its safe volts when the "
        "timer is not reset for watchdog_timeout_s (devices with AO expiration states only: cDAQ-9185/9189); "
        "none: no device watchdog",
        default="none",
        choices=("none", "hardware"),
    )
    watchdog_timeout_s: float = param(
        "s without a reset before the device watchdog expires (0 = the rig's stale limit, "
        "(watchdog.stale_periods + 1) control periods)",
        default=0.0,
        ge=0.0,
    )
    fake_device: str = param(
        "backend fake: file of a shared-memory fake device (AO registers and watchdog outlive the process, "
        "e.g. /dev/shm/pam_fake_daq); '' = the outputs are a list in the process",
        default="",
    )
    analog_inputs: dict[str, AnalogInput] = param("measured channels by name")
    encoder: dict[str, Encoder] = param("quadrature encoders by name", default={})
    analog_outputs: dict[str, AnalogOutput] = param("regulator inputs by chamber name")

    def validate(self, prefix: str) -> None:
        for name, output in self.analog_outputs.items():
            if output.min_v >= output.max_v:
                raise ConfigError(f"{prefix}.analog_outputs.{name}.min_v", "voltage range is inverted or empty")
        for name, channel in self.analog_inputs.items():
            if channel.plausible_min >= channel.plausible_max:
                raise ConfigError(f"{prefix}.analog_inputs.{name}.plausible_min", "band is inverted or empty")
