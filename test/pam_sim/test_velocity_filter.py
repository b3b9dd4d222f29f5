"""The one velocity estimate (`pam_sim.sensors.VelocityFilter`): its difference equation, its first
sample, bad settings, and the simulated plant and the DAQ bridge giving the same estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_hw.backends import FakeDaqBackend
from pam_hw.channels import DaqConfig
from pam_hw.daq_node import DaqSource
from pam_hw.simulated import simulated_plant_step
from pam_interfaces.config import ConfigError, load_section
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.plant import Plant
from pam_sim.sensors import VelocityFilter

from ..conftest import CONFIG


def test_without_a_time_constant_the_estimate_is_the_backward_difference() -> None:
    positions = [0.0, 0.01, 0.03, 0.02, 0.02]
    velocity = VelocityFilter(1, 0.01, 0.0)
    estimates = [float(velocity.update(np.array([p]))[0]) for p in positions]
    assert estimates == pytest.approx([0.0, 1.0, 2.0, -1.0, 0.0], abs=1e-12)  # the first sample has no predecessor


def test_a_ramp_is_followed_with_the_first_order_lag() -> None:
    """Slope 0.5 m/s from k = 0: v(k) = 0.5 (1 - (1 - alpha)^k), alpha = T / (tau + T) = 0.2."""
    period, tau = 0.01, 0.04
    velocity = VelocityFilter(2, period, tau)
    assert velocity.alpha == pytest.approx(0.2, rel=1e-15)
    for k in range(60):
        estimate = velocity.update(np.array([0.5 * k * period, -0.5 * k * period]))
        expected = 0.5 * (1.0 - 0.8**k)
        assert estimate == pytest.approx([expected, -expected], abs=1e-12), f"at k = {k}"
    assert estimate[0] > 0.4999  # settled: 0.8^59 < 2e-6


def test_the_estimate_is_a_copy_and_the_input_is_not_kept() -> None:
    velocity = VelocityFilter(1, 0.1, 0.0)
    position = np.array([1.0])
    velocity.update(position)
    position[0] = 5.0  # the caller reuses its buffer
    estimate = velocity.update(np.array([1.2]))
    assert estimate[0] == pytest.approx(2.0, abs=1e-12)
    estimate[0] = 99.0
    assert velocity.update(np.array([1.2]))[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(("period", "tau"), [(0.0, 0.1), (-0.01, 0.0), (math.nan, 0.0), (0.01, -1.0), (0.01, math.nan)])
def test_bad_settings_are_refused(period: float, tau: float) -> None:
    with pytest.raises(ValueError, match="velocity filter"):
        VelocityFilter(1, period, tau)


def test_plant_and_daq_bridge_estimate_the_same_velocity() -> None:
    """The fake DAQ reads the simulated plant through volts; with `velocity_filter_s` set, the bridge's
    estimate equals the plant's own (to the volts round trip) on a moving muscle."""
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"]["backend"] = "fake"
    params["plant"]["sensors"]["velocity_filter_s"] = 0.02
    rig = rig_section(params)
    config = load_section(DaqConfig, params["daq"], "daq")
    hidden = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    source = DaqSource(params, rig, FakeDaqBackend(simulated_plant_step(hidden, config, list(rig.chambers))))
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    fastest = 0.0
    for k in range(200):
        via_daq, direct = source.measure(), plant.measure()
        assert via_daq.velocity[0] == pytest.approx(direct.velocity[0], abs=1e-9), f"at tick {k}"
        fastest = max(fastest, abs(direct.velocity[0]))
        command = np.array([2e5 + 1e5 * math.sin(k / 10)])
        source.apply(command)
        plant.advance(command)
    assert fastest > 0.01  # m/s: the muscle moved, the comparison is not one of zeros


@pytest.mark.parametrize("tau", [-0.01, math.nan])
def test_a_bad_time_constant_on_the_daq_rig_names_the_key(tau: float) -> None:
    """On hardware the plant schema is not loaded: the bridge checks the key it reads itself."""
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"]["backend"] = "fake"
    params["plant"]["sensors"]["velocity_filter_s"] = tau
    with pytest.raises(ConfigError, match=r"plant\.sensors\.velocity_filter_s.*must be >= 0 s"):
        DaqSource(params, rig_section(params))
