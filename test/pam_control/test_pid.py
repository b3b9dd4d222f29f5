"""PI/PID law: clamps, anti-windup, derivative filter and bumpless start, with numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.laws.pid import Pid, PidConfig, PidLaw
from pam_interfaces.signals import Measurement, Reference

DT = 0.01


def config(**overrides: float) -> PidConfig:
    values = {
        "law": "pid",
        "kp_pa_per_unit": 1e6,
        "ki_pa_per_unit_s": 1e6,
        "kd_pa_s_per_unit": 0.0,
        "derivative_filter_s": 0.05,
        "output_min_pa": 0.0,
        "output_max_pa": 6e5,
    }
    values.update(overrides)
    return PidConfig(**values)


def test_output_is_clamped_and_integrator_does_not_wind_up() -> None:
    pid = Pid(config(), DT)
    for _ in range(1000):  # 10 s of a large positive error: output pinned at the top
        u = pid.update(error=1.0, measurement=0.0)
        assert u == 6e5
    # Kp * 1 m alone is past the clamp, so the integrator never ran
    assert pid.integral == 0.0
    # the error reverses: the output leaves saturation on the very next step
    u = pid.update(error=-0.01, measurement=0.0)
    assert u < 6e5


def test_integrator_stops_at_the_clamp() -> None:
    """Small error: the integral grows only until Kp e + Ki I reaches the clamp, then stops."""
    pid = Pid(config(kp_pa_per_unit=1e6, ki_pa_per_unit_s=1e6), DT)
    for _ in range(10000):  # 100 s; an unconditioned integral would reach 10 m s
        pid.update(error=0.1, measurement=0.0)
    assert pid.integral == pytest.approx((6e5 - 1e5) / 1e6, abs=0.1 * DT + 1e-9)


def test_derivative_filter_is_first_order() -> None:
    """A unit ramp of the measurement: filtered derivative -> -Kd with time constant Tf."""
    kd, tf = 2.0e5, 0.05
    pid = Pid(
        config(
            kp_pa_per_unit=0.0,
            ki_pa_per_unit_s=0.0,
            kd_pa_s_per_unit=kd,
            derivative_filter_s=tf,
            output_min_pa=-1e9,
            output_max_pa=1e9,
        ),
        DT,
    )
    pid.update(error=0.0, measurement=0.0)
    outputs = [pid.update(error=0.0, measurement=(k + 1) * DT) for k in range(100)]
    assert outputs[-1] == pytest.approx(-kd, rel=1e-6)
    # backward Euler: after n steps 1 - (tf/(tf+dt))^n of the final value
    n = 5
    assert outputs[n - 1] == pytest.approx(-kd * (1 - (tf / (tf + DT)) ** n), rel=1e-9)
    assert outputs[n - 1] / -kd == pytest.approx(1 - math.exp(-n * DT / tf), abs=0.05)


def test_bumpless_first_command_equals_last_applied() -> None:
    law = PidLaw(config(), chambers=1, period_s=DT)
    m = Measurement(np.array([0.05]), np.zeros(1), np.zeros(1), np.array([2e5]))
    law.reset(m, np.array([2.5e5]))
    first = law.compute(0.0, m, Reference(np.array([0.06]), np.zeros(1), np.zeros(1)))
    assert first[0] == pytest.approx(2.5e5)
    second = law.compute(DT, m, Reference(np.array([0.06]), np.zeros(1), np.zeros(1)))
    assert abs(second[0] - first[0]) < 0.02 * 2.5e5  # continues smoothly from there


def test_antagonistic_chamber_map() -> None:
    law = PidLaw(
        config(
            kp_pa_per_unit=1e5,
            ki_pa_per_unit_s=0.0,
            output_min_pa=-3e5,
            output_max_pa=3e5,
            chamber_bias_pa=(3e5, 3e5),
            chamber_gain=(1.0, -1.0),
        ),
        chambers=2,
        period_s=DT,
    )
    m = Measurement(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(2))
    p = law.compute(0.0, m, Reference(np.array([0.5]), np.zeros(1), np.zeros(1)))
    assert p.tolist() == pytest.approx([3e5 + 5e4, 3e5 - 5e4])


@pytest.mark.parametrize(
    "overrides",
    [{}, {"ki_pa_per_unit_s": 0.0}, {"kd_pa_s_per_unit": 2e4, "feedforward_pa": 1e5}, {"chamber_gain": [0.0, 1.0]}],
)
def test_the_kernel_tick_is_the_law_bit_for_bit(overrides: dict) -> None:
    """`pid_kernel` compiled (as the compiled in-process loop runs it) against `PidLaw` (the same functions
    as plain Python): bumpless start (or none: a zero first gain) and a second reset mid-run, errors
    through both clamps and back, the state handed back by `load_kernel_state`."""
    from pam_control.compiled import compiled
    from pam_control.laws import pid_kernel

    values = {"chamber_bias_pa": [3e5, 3e5], "chamber_gain": [1.0, -1.0], "kd_pa_s_per_unit": 1e3} | overrides
    law = PidLaw(config(**values), 2, DT)
    state, constants = law.kernel_state(), law.kernel_constants()
    reset, tick = compiled(pid_kernel.pid_reset), compiled(pid_kernel.pid_tick)
    applied = np.array([2.5e5, 3.5e5])
    law.reset(Measurement(np.zeros(1), np.zeros(1), np.zeros(1), applied), applied)
    reset(state, float(law.bias[0]), float(law.gain[0]), float(applied[0]))
    rng = np.random.default_rng(8)
    saturated = 0
    errors = np.concatenate([rng.normal(0.0, 0.05, 300), np.full(50, 2.0), np.full(50, -2.0)]).tolist()
    for index, error in enumerate(errors):
        if index == 150:  # a second bumpless reset mid-run: integrator, derivative and last reading restart
            law.reset(Measurement(np.zeros(1), np.zeros(1), np.zeros(1), applied[::-1]), applied[::-1])
            reset(state, float(law.bias[0]), float(law.gain[0]), float(applied[1]))
        y = float(rng.normal(0.02, 0.01))
        expected = law.compute(
            0.0,
            Measurement(np.array([y]), np.zeros(1), np.zeros(1), applied),
            Reference(np.array([error + y]), np.zeros(1), np.zeros(1)),
        )
        error_seen = (error + y) - y  # what the law computes from the reference and the reading
        u = tick(state, constants, error_seen, y)
        got = np.array([bias + gain * u for bias, gain in zip(law.bias.tolist(), law.gain.tolist(), strict=True)])
        assert np.array_equal(got.view(np.uint64), expected.view(np.uint64))
        saturated += u in (0.0, 6e5)
    assert saturated >= 50
    copy = PidLaw(config(**values), 2, DT)
    copy.load_kernel_state(state)
    assert np.array_equal(copy.kernel_state(), law.kernel_state())
    assert (copy.pid.integral, copy.pid.derivative) == (law.pid.integral, law.pid.derivative)
