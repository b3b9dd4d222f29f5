"""`plant_daq`: the NI-DAQ rig as the graph's plant node, with the same topics as `plant_sim`.

Reads the analog inputs (and encoder) once per control period, publishes state and
pressures, writes the regulator's applied pressures as volts. Start-up self-check before
the first tick; on a read timeout, a removed device, a NaN, implausible or stuck channel,
every output goes to the safe pressure at once and the node ends non-zero; on any exit
path (SIGINT, SIGTERM, exception) the outputs go safe before the tasks close.
`daq.backend: fake` runs a simulated plant behind the same calls (lockstep possible).
Without an NI-DAQmx driver: one line (DaqNotFoundError) and exit code 4.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from pam_hw.backends import DaqBackend, DaqFaultError, DaqNotFoundError, FakeDaqBackend, NidaqmxBackend
from pam_hw.bridge import DaqBridge, DaqInputError, DaqSelfCheckError
from pam_hw.channels import DaqConfig
from pam_hw.simulated import simulated_plant_step
from pam_interfaces.config import ConfigError, load_section
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement
from pam_sim.plant import Plant
from pam_sim.plant_node import PlantNode, run_plant


class DaqSource:
    """A DAQ backend + bridge as a plant source; every failure leaves the outputs safe."""

    def __init__(self, parameters: dict[str, Any], rig: RigConfig, backend: DaqBackend | None = None) -> None:
        self.config = load_section(DaqConfig, parameters.get("daq"), "daq")
        if self.config.watchdog_timeout_s == 0.0:  # the rig's stale limit
            stale_s = (rig.watchdog.stale_periods + 1) * rig.timing.period_s
            self.config = dataclasses.replace(self.config, watchdog_timeout_s=stale_s)
        self.bridge = DaqBridge(
            self.config,
            rig.outputs,
            rig.chambers,
            rig.limits.safe_pressure_pa,
            rig.timing.period_s,
            float(parameters.get("plant", {}).get("sensors", {}).get("velocity_filter_s", 0.0)),
            pressure_min_pa=rig.limits.pressure_min_pa,
            pressure_max_pa=rig.limits.pressure_max_pa,
        )
        if backend is None:
            if self.config.backend == "fake":
                plant = Plant(parameters.get("plant"), rig.timing.period_s, rig.timing.integration_step_s)
                backend = FakeDaqBackend(simulated_plant_step(plant, self.config, list(rig.chambers)))
            else:
                if rig.timing.lockstep:
                    raise ConfigError("rig.timing.mode", "plant_daq on hardware runs in realtime mode only")
                backend = NidaqmxBackend()
        self.backend = backend
        self.backend.start(self.config, rig.timing.control_rate_hz, safe_volts=self.bridge.safe_volts())
        self.backend.write(self.bridge.safe_volts())
        self.backend.kick()
        volts, counts = self._read()
        try:
            self.bridge.self_check(volts, counts)
        except DaqSelfCheckError:
            self.close()
            raise
        self._pending: Measurement | None = self.bridge.measurement(volts, counts)

    def _read(self) -> tuple[dict[str, float], dict[str, int]]:
        try:
            return self.backend.read()
        except DaqFaultError:
            self.safe()
            raise

    def measure(self) -> Measurement:
        if self._pending is not None:  # the self-check read is tick 0
            pending, self._pending = self._pending, None
            return pending
        volts, counts = self._read()
        try:
            return self.bridge.measurement(volts, counts)
        except DaqInputError:
            self.safe()
            raise

    def apply(self, pressures_pa: np.ndarray) -> None:
        """Write the volts, then reset the device watchdog (`daq.watchdog: hardware`): once per tick."""
        try:
            self.backend.write(self.bridge.output_volts(list(pressures_pa)))
            self.backend.kick()
        except DaqFaultError:
            self.safe()
            raise

    def safe(self) -> None:
        with contextlib.suppress(DaqFaultError):  # the device is gone: nothing more can be written
            self.backend.write(self.bridge.safe_volts())

    def close(self) -> None:
        """Safe outputs first, then the tasks close."""
        self.safe()
        self.backend.close()


def main() -> None:
    raise SystemExit(daq_exit_code(lambda: run_plant(lambda: PlantNode("plant_daq", DaqSource))))


def daq_exit_code(run: Callable[[], int]) -> int:
    """`run()`'s exit code, or one line and 4 (no NI-DAQmx driver) / 5 (self-check or DAQ fault)."""
    try:
        code = run()
    except DaqNotFoundError as err:
        print(f"DaqNotFoundError: {err}", file=sys.stderr)
        code = 4
    except (DaqSelfCheckError, DaqFaultError) as err:
        print(f"plant_daq: self-check failed: {err}", file=sys.stderr)
        code = 5
    return code


if __name__ == "__main__":
    main()
