"""numba form of one `pid` law tick (`PidLaw.reset` / `.compute`), for the compiled in-process loop.

`pam_control.laws.pid` stays the law (every node runs it); this is its arithmetic over float64
scalars and one state array, operation for operation (Python's `min`/`max` spelled as the
comparisons they make, so NaN takes the same branch), so the compiled loop (`pam_loop.fastloop`)
gives the Python loop's bits (`test/pam_tools/test_fastloop.py`). `PidLaw.kernel_state` /
`load_kernel_state` move the law's state in and out in `STATE` order. A change to `Pid.reset`,
`Pid.update` or `PidLaw.reset` / `compute` must be made here too; that test fails until both agree.
"""

from __future__ import annotations

import numpy as np

STATE = (
    "integral",
    "derivative",
    "last_measurement",  # valid if has_last_measurement (Pid._last_measurement is not None)
    "has_last_measurement",
    "bumpless_u",  # valid if has_bumpless_u (PidLaw._bumpless_u is not None)
    "has_bumpless_u",
)
CONSTANTS = ("kp", "ki", "kd", "derivative_filter_s", "feedforward_pa", "output_min_pa", "output_max_pa", "dt")


def pid_reset(state: np.ndarray, bias0: float, gain0: float, applied0: float) -> None:
    """`PidLaw.reset`: the first command after it equals the first chamber's applied pressure."""
    if gain0 != 0.0:
        state[4], state[5] = (applied0 - bias0) / gain0, 1.0


def pid_tick(state: np.ndarray, constants: np.ndarray, error: float, measurement: float) -> float:
    """u of `PidLaw.compute` (before the per-chamber bias + gain u): a pending bumpless reset, else `Pid.update`."""
    kp, ki, kd, tf, feedforward, u_min, u_max, dt = (
        constants[0],
        constants[1],
        constants[2],
        constants[3],
        constants[4],
        constants[5],
        constants[6],
        constants[7],
    )
    if state[5] != 0.0:  # PidLaw.compute with _bumpless_u pending: Pid.reset(error, y, pending)
        pending = state[4]
        state[5] = 0.0
        state[1] = 0.0
        state[2], state[3] = measurement, 1.0
        state[0] = 0.0
        if ki > 0.0:
            state[0] = (pending - feedforward - kp * error) / ki
        return pending
    if state[3] == 0.0:  # Pid.update
        state[2], state[3] = measurement, 1.0
    rate = -(measurement - state[2])
    state[2] = measurement
    state[1] = (tf * state[1] + kd * rate) / (tf + dt)
    proportional = feedforward + kp * error + state[1]
    candidate = state[0] + error * dt
    u = proportional + ki * candidate
    saturated_high = u > u_max and error > 0.0
    saturated_low = u < u_min and error < 0.0
    if not (saturated_high or saturated_low):
        state[0] = candidate
    u = proportional + ki * state[0]
    u = u_min if u_min > u else u  # max(u, output_min_pa)
    return u_max if u_max < u else u  # min(.., output_max_pa)
