"""DAQ backends behind one narrow interface: NI-DAQmx hardware, and a fake twin for tests.

The bridge only ever calls `start`, `read`, `write` and `close`; every `nidaqmx` call lives
in `NidaqmxBackend`, which imports the package lazily.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Protocol

from pam_hw.channels import DaqConfig


class DaqNotFoundError(RuntimeError):
    """No NI-DAQmx driver on this machine (or the device is absent)."""


class DaqFaultError(RuntimeError):
    """A read or write failed: timeout, device removed, overrun."""


class DaqBackend(Protocol):
    overruns: int

    def start(self, config: DaqConfig, rate_hz: float) -> None: ...

    def read(self) -> tuple[dict[str, float], dict[str, int]]:
        """Latest analog input volts by channel name, encoder counts by name."""
        ...

    def write(self, volts: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class NidaqmxBackend:
    """Hardware-timed analog inputs (sample clock at the rig rate, most recent sample read),
    a quadrature counter, on-demand analog outputs. Optionally through the NI gRPC Device Server."""

    def __init__(self) -> None:
        self.overruns = 0
        self._tasks: list = []

    def start(self, config: DaqConfig, rate_hz: float) -> None:
        try:
            import nidaqmx
            from nidaqmx.constants import (
                AcquisitionType,
                AngleUnits,
                EncoderType,
                ReadRelativeTo,
                TerminalConfiguration,
            )
        except ImportError as err:
            raise DaqNotFoundError(f"the nidaqmx package is not installed: {err}") from None
        options = {}
        if config.grpc_server:
            import grpc
            from nidaqmx.grpc_session_options import GrpcSessionOptions

            options["grpc_options"] = GrpcSessionOptions(
                grpc_channel=grpc.insecure_channel(config.grpc_server), session_name="pam_rigs"
            )
        try:
            self.ai = nidaqmx.Task(**options)
            self._tasks.append(self.ai)
            self.ai_names = list(config.analog_inputs)
            for channel in config.analog_inputs.values():
                self.ai.ai_channels.add_ai_voltage_chan(
                    f"{config.device}/{channel.physical}",
                    min_val=channel.min_v,
                    max_val=channel.max_v,
                    terminal_config=getattr(TerminalConfiguration, channel.terminal),
                )
            self.ai.timing.cfg_samp_clk_timing(rate_hz, sample_mode=AcquisitionType.CONTINUOUS)
            self.ai.in_stream.relative_to = ReadRelativeTo.MOST_RECENT_SAMPLE
            self.ai.in_stream.offset = -1
            self.counters = {}
            for name, encoder in config.encoder.items():
                task = nidaqmx.Task(**options)
                task.ci_channels.add_ci_ang_encoder_chan(
                    f"{config.device}/{encoder.physical}",
                    decoding_type=EncoderType.X_4,
                    units=AngleUnits.TICKS,
                    pulses_per_rev=max(encoder.counts_per_rev // 4, 1),
                )
                self.counters[name] = task
                self._tasks.append(task)
            self.ao = nidaqmx.Task(**options)
            self._tasks.append(self.ao)
            self.ao_names = list(config.analog_outputs)
            for output in config.analog_outputs.values():
                self.ao.ao_channels.add_ao_voltage_chan(
                    f"{config.device}/{output.physical}", min_val=output.min_v, max_val=output.max_v
                )
            for task in self._tasks:
                task.start()
            self.timeout = config.read_timeout_s
        except nidaqmx.errors.DaqNotFoundError as err:
            self.close()
            raise DaqNotFoundError(str(err)) from None
        except nidaqmx.errors.DaqError as err:
            self.close()
            raise DaqFaultError(f"device {config.device}: {err}") from None

    def read(self) -> tuple[dict[str, float], dict[str, int]]:
        import nidaqmx

        try:
            backlog = self.ai.in_stream.avail_samp_per_chan
            if backlog > 1:
                self.overruns += 1  # samples we did not get to: the loop is late
            values = self.ai.read(number_of_samples_per_channel=1, timeout=self.timeout)
            counts = {name: int(task.read()) for name, task in self.counters.items()}
        except nidaqmx.errors.DaqError as err:
            raise DaqFaultError(str(err)) from None
        flat = [v[0] if isinstance(v, list) else v for v in (values if len(self.ai_names) > 1 else [values])]
        return dict(zip(self.ai_names, (float(v) for v in flat), strict=True)), counts

    def write(self, volts: dict[str, float]) -> None:
        import nidaqmx

        try:
            values = [volts[name] for name in self.ao_names]
            self.ao.write(values if len(values) > 1 else values[0])
        except nidaqmx.errors.DaqError as err:
            raise DaqFaultError(str(err)) from None

    def close(self) -> None:
        for task in self._tasks:
            with contextlib.suppress(Exception):  # best effort: the outputs were made safe before
                task.close()
        self._tasks.clear()


class FakeDaqBackend:
    """A DAQ that records writes and plays inputs from a function of the written volts.

    `plant_step(volts) -> (ai volts, encoder counts)` is usually a simulated plant advanced
    one period (see `pam_hw.simulated`). Faults to inject: `timeout`, `removed`, `stuck`
    (a channel name frozen), `nan` (a channel name reading NaN), from read number `fault_at`.
    """

    def __init__(
        self,
        plant_step: Callable[[dict[str, float]], tuple[dict[str, float], dict[str, int]]],
        fault: str = "",
        fault_channel: str = "",
        fault_at: int = -1,
    ) -> None:
        self.plant_step = plant_step
        self.fault, self.fault_channel, self.fault_at = fault, fault_channel, fault_at
        self.writes: list[dict[str, float]] = []
        self.reads = 0
        self.overruns = 0
        self.started = False
        self.closed = False
        self._last_volts: dict[str, float] = {}
        self._frozen: float | None = None

    def start(self, config: DaqConfig, rate_hz: float) -> None:
        self.started = True
        self._last_volts = dict.fromkeys(config.analog_outputs, 0.0)

    def read(self) -> tuple[dict[str, float], dict[str, int]]:
        self.reads += 1
        faulty = 0 <= self.fault_at <= self.reads
        if faulty and self.fault == "timeout":
            raise DaqFaultError("read timed out (injected)")
        if faulty and self.fault == "removed":
            raise DaqFaultError("device removed (injected)")
        volts, counts = self.plant_step(self._last_volts)
        if faulty and self.fault == "nan":
            volts[self.fault_channel] = math.nan
        if faulty and self.fault == "stuck":
            self._frozen = volts[self.fault_channel] if self._frozen is None else self._frozen
            volts[self.fault_channel] = self._frozen
        return volts, counts

    def write(self, volts: dict[str, float]) -> None:
        self.writes.append(dict(volts))
        self._last_volts = dict(volts)

    def close(self) -> None:
        self.closed = True
