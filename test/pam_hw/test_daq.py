"""plant_daq's source against the fake backend: faults end safe at once, volts stay in range."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pam_hw.backends import DaqFaultError, FakeDaqBackend
from pam_hw.bridge import DaqInputError, DaqSelfCheckError
from pam_hw.channels import AnalogOutput, DaqConfig
from pam_hw.daq_node import DaqSource
from pam_hw.simulated import simulated_plant_step
from pam_interfaces.config import load_section
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.plant import Plant

from ..conftest import CONFIG


@pytest.fixture
def params() -> dict:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"]["backend"] = "fake"
    return params


def source_with(params: dict, **fault) -> tuple[DaqSource, FakeDaqBackend]:
    rig = rig_section(params)
    config = load_section(DaqConfig, params["daq"], "daq")
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    backend = FakeDaqBackend(simulated_plant_step(plant, config, list(rig.chambers)), **fault)
    return DaqSource(params, rig, backend), backend


@pytest.mark.parametrize(
    ("fault", "channel", "error"),
    [
        ("timeout", "", DaqFaultError),
        ("removed", "", DaqFaultError),
        ("nan", "contraction", DaqInputError),
        ("stuck", "muscle_pressure", DaqInputError),
    ],
)
def test_every_fault_ends_at_the_safe_output_within_two_periods(
    params: dict, fault: str, channel: str, error: type
) -> None:
    params["daq"]["stuck_periods"] = 3 if fault == "stuck" else 0
    params["plant"]["sensors"]["pressure"]["noise_std"] = 200.0  # a live transducer is never constant
    source, backend = source_with(params, fault=fault, fault_channel=channel, fault_at=20)
    source.measure()
    detected_at = None
    for period in range(100):
        try:
            source.apply(np.array([3e5]))
            source.measure()
        except error:
            detected_at = period
            break
    assert detected_at is not None, "the fault was not detected"
    assert detected_at <= 20 + 3 + 2  # detected within the stuck window, plus at most two periods
    assert backend.writes[-1] == {"muscle": 0.0}  # safe pressure 0 Pa -> 0 V, written at once
    source.close()
    assert backend.writes[-1] == {"muscle": 0.0} and backend.closed


def test_outputs_go_safe_before_the_task_closes(params: dict) -> None:
    source, backend = source_with(params)
    source.measure()
    source.apply(np.array([4e5]))
    assert backend.writes[-1]["muscle"] == pytest.approx(4e5 / 60000.0)
    source.close()
    assert backend.writes[-1] == {"muscle": 0.0}
    assert backend.closed


def test_self_check_names_the_failing_channel(params: dict) -> None:
    broken = copy.deepcopy(params)
    broken["daq"]["analog_inputs"]["muscle_pressure"]["plausible_min"] = 1e5  # rest reads 0 Pa
    with pytest.raises(DaqSelfCheckError, match="muscle_pressure"):
        source_with(broken)


def test_fake_daq_reproduces_the_simulation(params: dict) -> None:
    rig = rig_section(params)
    source, _ = source_with(params)
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    for k in range(200):
        via_daq, direct = source.measure(), plant.measure()
        assert via_daq.position[0] == pytest.approx(direct.position[0], abs=1e-12)
        assert via_daq.pressure_pa[0] == pytest.approx(direct.pressure_pa[0], abs=1e-6)
        command = np.array([2e5 + 1e5 * math.sin(k / 10)])
        source.apply(command)
        plant.advance(command)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=50))
@pytest.mark.slow
def test_no_write_ever_leaves_the_voltage_range(pressures: list[float]) -> None:
    channel = AnalogOutput(physical="ao0", pa_per_volt=60000.0, min_v=0.0, max_v=10.0)
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"]["backend"] = "fake"
    source, backend = source_with(params)
    for pressure in pressures:
        source.apply(np.array([pressure]))
        volts = backend.writes[-1]["muscle"]
        assert math.isfinite(volts) and channel.min_v <= volts <= channel.max_v


def test_without_a_driver_plant_daq_says_so_in_one_line(ros_domain: int) -> None:
    import subprocess
    import sys

    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_hw.daq_node",
            "--ros-args",
            "--params-file",
            str(CONFIG / "single_pam.yaml"),
            "-p",
            "rig.timing.mode:=realtime",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    if "DaqNotFoundError" not in result.stderr:
        pytest.skip("an NI-DAQmx driver is installed here")
    assert result.returncode == 4
    assert len([line for line in result.stderr.splitlines() if "DaqNotFoundError" in line]) == 1
