"""The shared-memory fake DAQ device and its watchdog model; the hardware watchdog alone after a SIGKILL."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pam_hw.backends import DaqFaultError
from pam_hw.daq_node import DaqSource
from pam_hw.fake_device import AO_NO_CHANGE, AO_VOLTAGE, FakeDaqDevice, FakeDeviceError, FakeWatchdogTask
from pam_interfaces.rig import read_rig_file, rig_section
from test.pam_loop.harness import start
from test.pam_loop.standin_loop import RUNNING, SAFE

from ..conftest import CONFIG


class State:
    def __init__(self, physical_channel: str, expiration_state: float, output_type: int) -> None:
        self.physical_channel, self.expiration_state, self.output_type = physical_channel, expiration_state, output_type


@pytest.fixture
def device_file(tmp_path: Path) -> Iterator[Path]:
    path = Path("/dev/shm") / f"pam_test_{os.getpid()}_{tmp_path.name}.fakedaq"
    yield path
    path.unlink(missing_ok=True)


def test_outputs_go_to_the_expiration_states_once_the_timer_is_not_reset(device_file: Path) -> None:
    device = FakeDaqDevice.create(device_file, ["Dev1/ao0", "Dev1/ao1", "Dev1/ao2"])
    watchdog = FakeWatchdogTask(device, timeout=0.01)
    watchdog.cfg_watchdog_ao_expir_states(
        [State("Dev1/ao0", 1.0, AO_VOLTAGE), State("Dev1/ao1", 2.0, AO_VOLTAGE), State("Dev1/ao2", 9.0, AO_NO_CHANGE)]
    )
    watchdog.start()
    device.write_ao([5.0, 6.0, 7.0])
    for _ in range(5):
        time.sleep(0.002)
        watchdog.reset_timer()
        assert not watchdog.expired
    other = FakeDaqDevice.attach(device_file)  # another process's view of the same device
    expiry = other.expiry_ns()
    assert expiry is not None
    assert other.outputs(expiry) == (5.0, 6.0, 7.0)
    assert other.outputs(expiry + 1) == (1.0, 2.0, 7.0)  # no-change channel keeps its value
    time.sleep(0.012)
    assert watchdog.expired
    watchdog.reset_timer()  # too late: latched
    assert other.outputs() == (1.0, 2.0, 7.0)
    with pytest.raises(FakeDeviceError, match="watchdog expired"):
        device.write_ao([5.0, 6.0, 7.0])
    watchdog.clear_expiration()
    device.write_ao([5.0, 6.0, 7.0])
    assert other.outputs() == (5.0, 6.0, 7.0)
    watchdog.close()
    time.sleep(0.012)
    assert other.outputs() == (5.0, 6.0, 7.0)  # disarmed: no expiry


def test_unknown_channel_and_foreign_file_are_refused(device_file: Path, tmp_path: Path) -> None:
    device = FakeDaqDevice.create(device_file, ["Dev1/ao0"])
    with pytest.raises(FakeDeviceError, match="no channel 'Dev1/ao7'"):
        FakeWatchdogTask(device).cfg_watchdog_ao_expir_states([State("Dev1/ao7", 0.0, AO_VOLTAGE)])
    (tmp_path / "junk").write_bytes(b"x" * 200)
    with pytest.raises(FakeDeviceError, match="not a version-1 fake device"):
        FakeDaqDevice.attach(tmp_path / "junk")


def daq_params(device: Path, rate: float = 500.0, watchdog: str = "hardware") -> dict:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["rig"]["timing"].update(control_rate_hz=rate, mode="realtime")
    params["daq"].update(backend="fake", fake_device=str(device), watchdog=watchdog)
    return params


def test_daq_source_arms_the_watchdog_with_the_safe_volts_and_the_stale_limit(device_file: Path) -> None:
    params = daq_params(device_file)
    DaqSource(params, rig_section(params)).close()
    _, _, timeout_ns, _ = FakeDaqDevice.attach(device_file).watchdog()
    assert timeout_ns == round(2 / 500.0 * 1e9)  # by default (stale_periods + 1) periods
    params["daq"]["watchdog_timeout_s"] = 0.05  # this test process is not realtime: room for its own lateness
    source = DaqSource(params, rig_section(params))
    device = FakeDaqDevice.attach(device_file)
    armed, expired, timeout_ns, _ = device.watchdog()
    assert (armed, expired, timeout_ns) == (True, False, 50_000_000)
    source.measure()
    source.apply(np.array([3e5]))
    assert device.outputs() == (5.0,)  # 3 bar at 60000 Pa/V
    time.sleep(0.06)  # no tick for longer than the timeout: the device watchdog put the safe volts out
    assert device.outputs() == (0.0,)
    assert device.outputs()[0] == source.bridge.safe_volts()["muscle"]
    with pytest.raises(DaqFaultError, match="watchdog expired"):
        source.apply(np.array([3e5]))
    source.close()


def test_a_fake_backend_watchdog_needs_a_device_file(device_file: Path) -> None:
    params = daq_params(device_file)
    params["daq"]["fake_device"] = ""
    with pytest.raises(DaqFaultError, match=r"needs daq\.fake_device"):
        DaqSource(params, rig_section(params))


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_after_a_sigkill_the_hardware_watchdog_alone_makes_the_outputs_safe(
    rate: float, tmp_path: Path, device_file: Path
) -> None:
    """No guard: the stand-in loop writes the device and resets its watchdog (timeout = the stale limit,
    2 periods) each tick at `rate`, and is killed; the device's own timer puts out the expiration states
    at last reset + timeout, i.e. within the stale limit of the kill. A run whose loop was late by the
    timeout before the kill (this VM, see harness.start_warm) expired early: it is started again."""
    for _ in range(3):
        run = start(
            tmp_path,
            "--rate",
            str(rate),
            "--output",
            "fake_daq",
            "--device",
            str(device_file),
            "--watchdog",
            "--no-guard",
        )
        try:
            time.sleep(0.2)
            device = FakeDaqDevice.attach(device_file)
            if device.expired():
                continue
            assert device.outputs() == RUNNING
            run.fault(signal.SIGKILL)
            assert run.loop.wait(timeout=5.0) == -signal.SIGKILL
        finally:
            run.stop()
            run.lifeline_path.unlink(missing_ok=True)
        expiry = device.expiry_ns()
        assert expiry is not None
        assert 0 < expiry - run.fault_ns <= round(2 / rate * 1e9)  # the last reset came before the kill
        assert device.outputs(expiry) == RUNNING
        assert device.outputs(expiry + 1) == SAFE
        time.sleep(max(expiry - time.monotonic_ns(), 0) * 1e-9 + 0.001)
        assert device.outputs() == SAFE
        assert device.expired()
        return
    raise AssertionError("3 stand-in runs in a row expired the device watchdog before the kill")
