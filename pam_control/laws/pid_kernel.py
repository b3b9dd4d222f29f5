"""The `pid` law's equations, over a state array: one source for the law object and the compiled loop.

`pam_control.laws.pid.Pid` / `PidLaw` keep their state in a `STATE`-ordered list and call these
functions as plain Python (every node, the Python in-process loop); the compiled in-process loop
(`pam_loop.fastloop`) runs them compiled by numba on float64 arrays (`PidLaw.kernel_state` /
`load_kernel_state` move the state in and out). Python's `min`/`max` are spelled as the comparisons
they make, so NaN takes the same branch on both (`test/pam_control/test_pid.py`, bit for bit).
"""

from __future__ import annotations

from typing import Any

from pam_control.compiled import kernel_step

Floats = Any  # a list of Python floats (the law object) or a float64 array (the compiled loop)

STATE = (
    "integral",
    "derivative",
    "last_measurement",  # valid if has_last_measurement
    "has_last_measurement",
    "bumpless_u",  # valid if has_bumpless_u: the first command after a reset
    "has_bumpless_u",
)
CONSTANTS = ("kp", "ki", "kd", "derivative_filter_s", "feedforward_pa", "output_min_pa", "output_max_pa", "dt")
_INTEGRAL, _DERIVATIVE, _LAST, _HAS_LAST, _BUMPLESS, _HAS_BUMPLESS = range(6)
_KP, _KI, _KD, _TF, _FEEDFORWARD, _U_MIN, _U_MAX, _DT = range(8)


def initial_state() -> list[float]:
    """A PID that has seen nothing: no integral, no derivative, no last reading, no reset pending."""
    return [0.0] * len(STATE)


@kernel_step
def pid_start(state: Floats, constants: Floats, error: float, measurement: float, output: float) -> None:
    """Bumpless start (`Pid.reset`): the integrator takes the value that makes u(error) == `output`."""
    ki = constants[_KI]
    state[_DERIVATIVE] = 0.0
    state[_LAST], state[_HAS_LAST] = measurement, 1.0
    state[_INTEGRAL] = 0.0
    if ki > 0.0:
        state[_INTEGRAL] = (output - constants[_FEEDFORWARD] - constants[_KP] * error) / ki


@kernel_step
def pid_update(state: Floats, constants: Floats, error: float, measurement: float) -> float:
    """u for this period (`Pid.update`): PID on the error, the derivative on the measurement through a
    backward-Euler first-order filter, conditional integration (the integrator stops while the output
    is saturated in the direction the error pushes), u clamped to [output_min, output_max]."""
    kp, ki, kd, tf, dt = constants[_KP], constants[_KI], constants[_KD], constants[_TF], constants[_DT]
    u_min, u_max = constants[_U_MIN], constants[_U_MAX]
    if state[_HAS_LAST] == 0.0:
        state[_LAST], state[_HAS_LAST] = measurement, 1.0
    rate = -(measurement - state[_LAST])
    state[_LAST] = measurement
    state[_DERIVATIVE] = (tf * state[_DERIVATIVE] + kd * rate) / (tf + dt)
    proportional = constants[_FEEDFORWARD] + kp * error + state[_DERIVATIVE]
    candidate = state[_INTEGRAL] + error * dt
    u = proportional + ki * candidate
    saturated_high = u > u_max and error > 0.0
    saturated_low = u < u_min and error < 0.0
    if not (saturated_high or saturated_low):
        state[_INTEGRAL] = candidate
    u = proportional + ki * state[_INTEGRAL]
    u = u_min if u_min > u else u  # max(u, output_min_pa)
    return u_max if u_max < u else u  # min(.., output_max_pa)


def pid_reset(state: Floats, bias0: float, gain0: float, applied0: float) -> None:
    """`PidLaw.reset`: the first command after it equals the first chamber's applied pressure (a zero
    first gain: no bumpless start)."""
    if gain0 != 0.0:
        state[_BUMPLESS], state[_HAS_BUMPLESS] = (applied0 - bias0) / gain0, 1.0


def pid_tick(state: Floats, constants: Floats, error: float, measurement: float) -> float:
    """u of `PidLaw.compute` (before the per-chamber bias + gain u): a pending bumpless start, else an update."""
    if state[_HAS_BUMPLESS] != 0.0:
        pending = state[_BUMPLESS]
        state[_HAS_BUMPLESS] = 0.0
        pid_start(state, constants, error, measurement, pending)
        return pending
    return pid_update(state, constants, error, measurement)
