"""The DAQ output stage clamps to the rig's pressure limits (a bring-up cap holds), not only the volts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section

from ..conftest import CONFIG
from .test_daq import source_with


@pytest.mark.parametrize("cap_pa", [50_000.0, 600_000.0])
def test_every_write_stays_inside_the_rig_pressure_limits(cap_pa: float) -> None:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["daq"]["backend"] = "fake"
    params["rig"]["limits"]["pressure_max_pa"] = cap_pa  # `--set rig.limits.pressure_max_pa=50000`
    source, backend = source_with(params)
    pa_per_volt = params["daq"]["analog_outputs"]["muscle"]["pa_per_volt"]
    for pressure in (5e6, 1e6, cap_pa + 1.0, -1e5, math.nan, cap_pa / 2):
        source.apply(np.array([pressure]))
        written_pa = backend.writes[-1]["muscle"] * pa_per_volt
        assert 0.0 <= written_pa <= cap_pa + 1e-6
    assert backend.writes[1]["muscle"] * pa_per_volt == pytest.approx(cap_pa)  # 5 MPa -> the cap, not 10 V
    assert source.bridge.clamped == 4  # 5 MPa, 1 MPa, cap + 1 Pa, -100 kPa (NaN goes safe, counted elsewhere)


@pytest.mark.parametrize("periods", [0, 2, 20])
def test_no_rig_can_promise_a_slower_watchdog(periods: int) -> None:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    params["rig"]["watchdog"]["stale_periods"] = periods
    with pytest.raises(ConfigError, match=r"rig\.watchdog\.stale_periods"):
        rig_section(params)
