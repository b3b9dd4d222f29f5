"""A numba copy of `PressureRegulator.check_stale` and `.apply`, for the compiled in-process loop ONLY.

`pam_control.regulator.PressureRegulator` stays the one place of every limit for every node, the
DAQ bridge and the Python in-process loop. This copy exists because the compiled whole-run loop
(`pam_loop.fastloop`, issue 15: >= 200x real time at 1 kHz leaves 5 us per tick, no Python call
fits) cannot call a Python object per tick. It serves that loop and nothing else: a node that
imports it is a bug. It is the regulator's own code written over float64 arrays, the same
comparisons in the same order (Python's `min`/`max` spelled as the comparisons they make, so NaN
takes the same branch), so it gives the same bits and the same counters:
`test/pam_control/test_regulator_kernel.py` drives it and `PressureRegulator` through every
decision (accepted, clipped, slewed, NaN, latched, stale -> safe, stale -> hold, stale -> latch,
future, too old, out of order) and compares outputs, flags and counters exactly. A change to
`PressureRegulator.apply`, `check_stale`, `emergency_stop`, `_set` or `_set_floats` must be made
here too; that test fails until both agree.

The regulator's state lives in a float array (`STATE` order; booleans and "None" as 0.0/1.0 flags),
its settings in another (`PARAMS`), its counters in an int64 array in `RegulatorCounters` field
order (`COUNTERS`). `pack` builds them from a PressureRegulator, `unpack_counters` reads them back.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pam_control import regulator as regulator_module
from pam_control.regulator import PressureRegulator, RegulatorCounters

STATE = (
    "latched",  # 1.0: latched (PressureRegulator.latched is not None)
    "stale",
    "has_last_stamp",  # _last_stamp_s is not None
    "last_stamp",
    "has_fresh_since",
    "fresh_since",
    "has_last_change",
    "last_change",
    "has_first_check",
    "first_check",
    "decision",  # index into DECISIONS
)
# "time_slack": `regulator.TIME_SLACK_S`, passed as data: numba freezes a global into the machine code it
# caches, keyed on this file only, so an edited TIME_SLACK_S in regulator.py kept the old value here
# (a latched NaN run: 249 rejected_latched in the compiled loop against 224 in the Python loop)
PARAMS = (
    "period",
    "stale_limit",
    "trip_age",
    "pressure_min",
    "pressure_max",
    "slew",
    "safe",
    "latch",
    "action_safe",
    "time_slack",
)
COUNTERS = tuple(field.name for field in dataclasses.fields(RegulatorCounters))
DECISIONS = ("none", "accepted", "latched", "wrong_length", "nonfinite", "future", "too_old", "out_of_order")

# indices, read by numba as compile-time constants (test_regulator_kernel checks them against the tuples)
_LATCHED, _STALE, _HAS_LAST_STAMP, _LAST_STAMP, _HAS_FRESH, _FRESH = 0, 1, 2, 3, 4, 5
_HAS_LAST_CHANGE, _LAST_CHANGE, _HAS_FIRST_CHECK, _FIRST_CHECK, _DECISION = 6, 7, 8, 9, 10
_PERIOD, _STALE_LIMIT, _TRIP_AGE, _LOW, _HIGH, _SLEW, _SAFE, _LATCH, _ACTION_SAFE, _TIME_SLACK = range(10)
_ACCEPTED, _NONFINITE, _WRONG_LENGTH, _OUT_OF_ORDER, _FUTURE, _TOO_OLD = 0, 1, 2, 3, 4, 5
_CLIPPED, _SLEW_LIMITED, _STALE_EVENTS, _REJECTED_LATCHED = 6, 7, 8, 9
_D_ACCEPTED, _D_LATCHED, _D_WRONG_LENGTH, _D_NONFINITE, _D_FUTURE, _D_TOO_OLD, _D_OUT_OF_ORDER = 1, 2, 3, 4, 5, 6, 7


def pack(regulator: PressureRegulator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(state, params, counters, applied) arrays of `regulator` as it is now (copies)."""
    r, limits = regulator, regulator.limits
    optional = {"last_stamp": r._last_stamp_s, "fresh_since": r._fresh_since_s}
    optional |= {"last_change": r._last_change_s, "first_check": r._first_check_s}
    named = {"latched": float(r.latched is not None), "stale": float(r.stale)}
    for name, value in optional.items():
        named["has_" + name] = float(value is not None)
        named[name] = 0.0 if value is None else float(value)
    named["decision"] = float(DECISIONS.index(r.decision))
    settings = {
        "period": r.period_s,
        "stale_limit": r.stale_limit_s,
        "trip_age": r.trip_age_s,
        "pressure_min": limits.pressure_min_pa,
        "pressure_max": limits.pressure_max_pa,
        "slew": limits.pressure_slew_pa_per_s,
        "safe": limits.safe_pressure_pa,
        "latch": float(r.watchdog.latch),
        "action_safe": float(r.watchdog.stale_action == "safe"),
        "time_slack": regulator_module.TIME_SLACK_S,  # read now, as PressureRegulator reads it
    }
    state = np.array([named[name] for name in STATE])
    params = np.array([float(settings[name]) for name in PARAMS])
    counters = np.array([getattr(r.counters, name) for name in COUNTERS], dtype=np.int64)
    return state, params, counters, np.array(r.applied, dtype=float)


def unpack_counters(counters: np.ndarray) -> RegulatorCounters:
    """The counters array as `RegulatorCounters`."""
    return RegulatorCounters(**{name: int(value) for name, value in zip(COUNTERS, counters, strict=True)})


def regulator_check_stale(
    state: np.ndarray, params: np.ndarray, counters: np.ndarray, applied: np.ndarray, now: float
) -> bool:
    """`PressureRegulator.check_stale(now)`; `applied` is the regulator's output, updated in place."""
    if state[_HAS_FIRST_CHECK] == 0.0:
        state[_HAS_FIRST_CHECK], state[_FIRST_CHECK] = 1.0, now
    if state[_LATCHED] != 0.0:
        return True
    since = state[_FRESH] if state[_HAS_FRESH] != 0.0 else state[_FIRST_CHECK]
    if now - since > params[_TRIP_AGE] + params[_TIME_SLACK]:
        if state[_STALE] == 0.0:
            counters[_STALE_EVENTS] += 1
        state[_STALE] = 1.0
        if params[_LATCH] != 0.0:  # emergency_stop: latched, then _set(safe)
            state[_LATCHED] = 1.0
        if params[_LATCH] != 0.0 or params[_ACTION_SAFE] != 0.0:  # _set(np.full_like(applied, safe))
            safe = params[_SAFE]  # finite (Limits: inside the pressure range), so _set keeps it
            changed = False
            for i in range(applied.shape[0]):
                changed |= safe != applied[i]  # not np.array_equal
            if state[_HAS_LAST_CHANGE] == 0.0 or changed:
                state[_HAS_LAST_CHANGE], state[_LAST_CHANGE] = 1.0, now
            for i in range(applied.shape[0]):
                applied[i] = safe
        return True
    return False


def regulator_apply(
    state: np.ndarray,
    params: np.ndarray,
    counters: np.ndarray,
    applied: np.ndarray,
    setpoint: np.ndarray,
    stamp: float,
    now: float,
) -> None:
    """`PressureRegulator.apply(setpoint, stamp, now)`; `applied` (the output) is updated in place."""
    n = applied.shape[0]
    if state[_LATCHED] != 0.0:
        state[_DECISION] = _D_LATCHED
        counters[_REJECTED_LATCHED] += 1
        return
    if setpoint.shape[0] != n:
        state[_DECISION] = _D_WRONG_LENGTH
        counters[_WRONG_LENGTH] += 1
        return
    for i in range(n):
        if not math.isfinite(setpoint[i]):
            state[_DECISION] = _D_NONFINITE
            counters[_NONFINITE] += 1
            return
    # admit: out_of_window, then the order
    slack = params[_TIME_SLACK]
    if not math.isfinite(stamp) or stamp > now + params[_PERIOD] + slack:
        state[_DECISION] = _D_FUTURE
        counters[_FUTURE] += 1
        return
    if stamp < now - params[_STALE_LIMIT] - slack:
        state[_DECISION] = _D_TOO_OLD
        counters[_TOO_OLD] += 1
        return
    if state[_HAS_LAST_STAMP] != 0.0 and stamp <= state[_LAST_STAMP]:
        state[_DECISION] = _D_OUT_OF_ORDER
        counters[_OUT_OF_ORDER] += 1
        return
    state[_HAS_LAST_STAMP], state[_LAST_STAMP] = 1.0, stamp
    state[_HAS_FRESH], state[_FRESH] = 1.0, now
    state[_STALE] = 0.0
    low, high, period = params[_LOW], params[_HIGH], params[_PERIOD]
    elapsed = period if state[_HAS_LAST_CHANGE] == 0.0 else now - state[_LAST_CHANGE]
    elapsed = 0.0 if elapsed < 0.0 else elapsed  # max(elapsed, 0.0): 0.0 > elapsed
    max_step = params[_SLEW] * (period if period < elapsed else elapsed)  # min(.., period_s)
    clipped = slewed = False
    limited = np.empty(n)
    for i in range(n):
        value, previous = setpoint[i], applied[i]
        clamped = low if low > value else value  # max(value, low)
        clamped = high if high < clamped else clamped  # min(.., high)
        clipped |= clamped != value
        floor, ceiling = previous - max_step, previous + max_step
        bounded = floor if floor > clamped else clamped  # max(clamped, previous - max_step)
        bounded = ceiling if ceiling < bounded else bounded  # min(.., previous + max_step)
        slewed |= bounded != clamped
        limited[i] = bounded
    counters[_CLIPPED] += clipped
    counters[_SLEW_LIMITED] += slewed
    counters[_ACCEPTED] += 1
    state[_DECISION] = _D_ACCEPTED
    finite = True  # _set_floats
    for i in range(n):
        finite &= math.isfinite(limited[i])
    if not finite:  # _set: defensive, never let NaN out
        for i in range(n):
            limited[i] = params[_SAFE]
    changed = False
    for i in range(n):
        changed |= limited[i] != applied[i]
    if state[_HAS_LAST_CHANGE] == 0.0 or changed:
        state[_HAS_LAST_CHANGE], state[_LAST_CHANGE] = 1.0, now
    for i in range(n):
        applied[i] = limited[i]
