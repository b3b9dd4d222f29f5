"""DAQ backends behind one narrow interface: NI-DAQmx hardware, and a fake twin for tests.

The bridge only ever calls `start`, `read`, `write`, `kick` and `close`; every `nidaqmx` call
lives in `NidaqmxBackend`, which imports the package lazily.

`daq.watchdog: hardware` arms the device's watchdog timer (a DAQmx watchdog timer task with
analog-output expiration states = the safe volts, timeout = the rig's stale limit); the loop
resets it once per tick with `kick()`, and if the loop dies or stalls the device itself puts
the outputs at the safe volts. Which devices can do that, as far as NI's manuals say:
- AO expiration states: the CompactDAQ Ethernet chassis cDAQ-9185 and cDAQ-9189 ("Analog
  output, digital output, and counter output channels can be configured to transition to an
  expiration state", cDAQ-9185/9189 User Manual, Watchdog Timer,
  https://www.ni.com/docs/en-US/bundle/cdaq-9185/page/watchdog-timer.html); timer up to
  (2^32 - 1) x 25 ns; after expiry the chassis performs no operation until it is reset.
- Digital lines only, no AO: X Series (PCIe/PXIe-63xx: "A watchdog timer can be set for all DIO
  and PFI lines", X Series User Manual, Watchdog Timer) and the USB-6453.
- Not confirmed either way (no NI page found): the USB cDAQ chassis (cDAQ-9171/9174/9178/9179),
  M Series (e.g. the USB-6215 of `config/ankle.yaml`), the PXIe-6738/6739 AO modules. There the
  task creation or `cfg_watchdog_ao_expir_states` raises and `start` says so (DaqFaultError).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

from pam_hw.channels import DaqConfig


class DaqNotFoundError(RuntimeError):
    """No NI-DAQmx driver on this machine (or the device is absent)."""


class DaqFaultError(RuntimeError):
    """A read or write failed: timeout, device removed, overrun."""


class DaqBackend(Protocol):
    overruns: int

    def start(self, config: DaqConfig, rate_hz: float, safe_volts: Mapping[str, float] | None = None) -> None:
        """Open the tasks; with `config.watchdog == "hardware"` first arm the device watchdog
        (expiration states `safe_volts`, timeout `config.watchdog_timeout_s`)."""
        ...

    def kick(self) -> None:
        """Reset the device watchdog timer: once per tick, after the write (no-op without one)."""
        ...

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
        self.watchdog: Any = None

    def start(self, config: DaqConfig, rate_hz: float, safe_volts: Mapping[str, float] | None = None) -> None:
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
        if config.watchdog == "hardware":  # first: a cDAQ chassis starts it only with no other task running
            self.watchdog = _start_watchdog(config, require_safe_volts(config, safe_volts), options)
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

    def kick(self) -> None:
        if self.watchdog is None:
            return
        import nidaqmx

        try:
            self.watchdog.reset_timer()
        except nidaqmx.errors.DaqError as err:
            raise DaqFaultError(f"watchdog reset failed: {err}") from None

    def close(self) -> None:
        for task in self._tasks:
            with contextlib.suppress(Exception):  # best effort: the outputs were made safe before
                task.close()
        self._tasks.clear()
        if self.watchdog is not None:  # last: closing it disarms the device watchdog
            with contextlib.suppress(Exception):
                self.watchdog.close()
            self.watchdog = None


def require_safe_volts(config: DaqConfig, safe_volts: Mapping[str, float] | None) -> dict[str, float]:
    missing = [name for name in config.analog_outputs if safe_volts is None or name not in safe_volts]
    if missing:
        raise DaqFaultError(f"daq.watchdog: hardware needs the safe volts of every output; none for {missing[0]!r}")
    assert safe_volts is not None
    if not config.watchdog_timeout_s > 0.0:
        raise DaqFaultError("daq.watchdog_timeout_s: not resolved to the rig's stale limit before start")
    return {name: float(safe_volts[name]) for name in config.analog_outputs}


def _start_watchdog(config: DaqConfig, safe_volts: dict[str, float], options: dict) -> Any:
    """A started DAQmx watchdog timer task whose expiration puts every AO at its safe volts."""
    import nidaqmx
    from nidaqmx.constants import WatchdogAOExpirState
    from nidaqmx.system.watchdog import AOExpirationState, WatchdogTask

    task = None
    try:
        task = WatchdogTask(config.device, timeout=config.watchdog_timeout_s, **options)
        task.cfg_watchdog_ao_expir_states(
            [
                AOExpirationState(f"{config.device}/{output.physical}", safe_volts[name], WatchdogAOExpirState.VOLTAGE)
                for name, output in config.analog_outputs.items()
            ]
        )
        task.start()
    except nidaqmx.errors.DaqNotFoundError as err:
        raise DaqNotFoundError(str(err)) from None
    except nidaqmx.errors.DaqError as err:
        if task is not None:
            with contextlib.suppress(Exception):
                task.close()
        raise DaqFaultError(
            f"device {config.device} refused a watchdog timer task with analog-output expiration states ({err}); "
            "only some devices have them (cDAQ-9185/9189, see pam_hw.backends): set daq.watchdog: none"
        ) from None
    return task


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
        self._names: list[str] = []
        self.device: Any = None  # pam_hw.fake_device.FakeDaqDevice when daq.fake_device is set
        self.watchdog: Any = None

    def start(self, config: DaqConfig, rate_hz: float, safe_volts: Mapping[str, float] | None = None) -> None:
        """With `config.fake_device`, the outputs (and the watchdog) live in that shared-memory device."""
        self.started = True
        self._last_volts = dict.fromkeys(config.analog_outputs, 0.0)
        self._names = list(config.analog_outputs)
        if config.fake_device:
            from pam_hw.fake_device import AO_VOLTAGE, FakeDaqDevice, FakeWatchdogTask

            physical = [f"{config.device}/{o.physical}" for o in config.analog_outputs.values()]
            self.device = FakeDaqDevice.create(Path(config.fake_device), physical)
            if config.watchdog == "hardware":
                volts = require_safe_volts(config, safe_volts)
                self.watchdog = FakeWatchdogTask(self.device, timeout=config.watchdog_timeout_s)
                self.watchdog.cfg_watchdog_ao_expir_states(
                    [_Expiration(p, volts[n], AO_VOLTAGE) for p, n in zip(physical, self._names, strict=True)]
                )
                self.watchdog.start()
        elif config.watchdog == "hardware":
            raise DaqFaultError("daq.watchdog: hardware on the fake backend needs daq.fake_device (a device file)")

    def read(self) -> tuple[dict[str, float], dict[str, int]]:
        self.reads += 1
        faulty = 0 <= self.fault_at <= self.reads
        if faulty and self.fault == "timeout":
            raise DaqFaultError("read timed out (injected)")
        if faulty and self.fault == "removed":
            raise DaqFaultError("device removed (injected)")
        if self.device is not None:  # what the pins carry: the expiration states once the watchdog expired
            self._last_volts = dict(zip(self._names, self.device.outputs(), strict=True))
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
        if self.device is not None:
            from pam_hw.fake_device import FakeDeviceError

            try:
                self.device.write_ao([volts[name] for name in self._names])
            except FakeDeviceError as err:
                raise DaqFaultError(str(err)) from None

    def kick(self) -> None:
        if self.watchdog is not None:
            self.watchdog.reset_timer()

    def close(self) -> None:
        self.closed = True
        if self.watchdog is not None:
            self.watchdog.close()
            self.watchdog = None


class _Expiration:
    """The fields of `nidaqmx.system.watchdog.AOExpirationState`, without importing nidaqmx."""

    def __init__(self, physical_channel: str, expiration_state: float, output_type: int) -> None:
        self.physical_channel, self.expiration_state, self.output_type = physical_channel, expiration_state, output_type
