"""Scenario switches take effect after their time: a run that ends on one ends on the value it held."""

from __future__ import annotations

import numpy as np
import pytest

from pam_control.reference import Pulse, SineThenSawtooth, Steps
from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess

from ..conftest import CONFIG


def test_a_step_takes_effect_after_its_time() -> None:
    steps = Steps(kind="steps", times_s=(0.0, 10.0, 20.0), values=(0.06, 0.08, 0.07))
    assert [steps.at(t)[0] for t in (0.0, 5.0, 10.0, 10.001, 20.0, 20.001, 99.0)] == [
        0.06,
        0.06,
        0.06,
        0.08,
        0.08,
        0.07,
        0.07,
    ]


def test_a_pulse_edge_takes_effect_after_its_time() -> None:
    pulse = Pulse(kind="pulse", low=0.07, high=0.09, period_s=10.0, duty=0.5)
    at = {t: pulse.at(t)[0] for t in (0.0, 2.5, 5.0, 5.001, 9.999, 10.0, 10.001, 15.0, 15.001, 20.0)}
    assert at == {
        0.0: 0.09,
        2.5: 0.09,
        5.0: 0.09,
        5.001: 0.07,
        9.999: 0.07,
        10.0: 0.07,
        10.001: 0.09,
        15.0: 0.09,
        15.001: 0.07,
        20.0: 0.07,
    }


def test_the_paper_kinds_switch_after_t1_too() -> None:
    kind = SineThenSawtooth(
        kind="sine_then_sawtooth",
        amplitude=26.0,
        omega_rad_s=np.pi / 5,
        phase_s=2.5,
        switch_s=5.0,
        offset=15.0,
        sawtooth_amplitude=37.0,
    )
    assert kind.at(5.0)[0] == pytest.approx(26.0 * (np.sin(np.pi / 5 * 2.5) + 1.0))  # still the sine at t1


@pytest.mark.parametrize("loop", ["python", "auto"])
def test_a_10_s_steps_run_ends_on_the_step_before_not_on_the_next(loop: str) -> None:
    """single_pam `steps` (0.06 m, 0.08 m from 10 s): a 10 s run's last tick (t = 10 s) keeps 0.06 m;
    it drew 0.08 m there (a 20 mm error and the 6 bar pressure cap at the last tick)."""
    params = read_rig_file(CONFIG / "single_pam.yaml")
    run = run_inprocess(params, "pid", "steps", 10.0, loop=loop)
    assert run.t_s[-1] == 10.0
    assert run.reference[-1, 0] == 0.06 and np.all(run.reference[:, 0] == 0.06)
    assert abs(run.reference[-1, 0] - run.position[-1, 0]) < 1e-4  # m: settled on 60 mm
    assert abs(run.setpoint_pa[-1, 0] - run.setpoint_pa[-2, 0]) < 1e3  # Pa: no jump at the last tick
    longer = run_inprocess(params, "pid", "steps", 10.1, loop=loop)
    assert longer.reference[len(run.t_s), 0] == 0.08  # the step starts on the tick after 10 s
    np.testing.assert_array_equal(longer.reference[: len(run.t_s)], run.reference)
