"""The pressure regulator's equations, over flat arrays: the one source of every limit and of the watchdog.

`pam_control.regulator.PressureRegulator` (every node, the DAQ bridge, the Python in-process loop)
keeps its state in the arrays these functions take (Python lists there) and calls them as plain
Python; the compiled in-process loop (`pam_loop.fastloop`: at 1 kHz and >= 200x real time no Python
call per tick fits) runs them compiled by numba on float64 arrays, from `pack`. The same code on
both, so the same bits and counters: `test/pam_control/test_regulator_kernel.py` drives the object
and the compiled functions through every decision and compares them exactly. Python's `min`/`max`
are spelled as the comparisons they make, so NaN takes the same branch everywhere.

The state is a float array (`STATE` order; booleans and "None" as 0.0/1.0 flags), the settings
another (`PARAMS`), the counters an int array in `RegulatorCounters` field order (`COUNTERS`), the
output `applied` one pressure per chamber. `DECISIONS` names what the last `apply` did.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from pam_control.compiled import kernel_step

if TYPE_CHECKING:
    from pam_control.regulator import PressureRegulator

# The arrays: numpy float64 (int64 counters) in the compiled loop, lists of Python floats (ints) in the
# object. Both index alike and give the same IEEE results.
Floats = Any
Counts = Any


@dataclasses.dataclass
class RegulatorCounters:
    """What the regulator did to its inputs, for /diagnostics."""

    accepted: int = 0
    rejected_nonfinite: int = 0  # a NaN or infinite value
    rejected_wrong_length: int = 0  # not one value per chamber
    rejected_out_of_order: int = 0
    rejected_future: int = 0
    rejected_too_old: int = 0
    clipped: int = 0
    slew_limited: int = 0
    stale_events: int = 0
    rejected_latched: int = 0


STATE = (
    "latched",  # 1.0: latched (PressureRegulator.latched is not None)
    "stale",
    "has_last_stamp",  # the stamp of the last accepted setpoint is known
    "last_stamp",
    "has_fresh_since",  # own clock: when the last accepted command was current
    "fresh_since",
    "has_last_change",  # own clock: when `applied` last changed
    "last_change",
    "has_first_check",
    "first_check",
    "decision",  # index into DECISIONS
)
# "time_slack": `regulator.TIME_SLACK_S` as data: numba freezes a global into the machine code it caches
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
_D_NONE, _D_ACCEPTED, _D_LATCHED, _D_WRONG_LENGTH, _D_NONFINITE, _D_FUTURE, _D_TOO_OLD, _D_OUT_OF_ORDER = range(8)
# the counter of each refusal, by decision (none and accepted count elsewhere)
_REFUSAL_COUNTER = (-1, -1, _REJECTED_LATCHED, _WRONG_LENGTH, _NONFINITE, _FUTURE, _TOO_OLD, _OUT_OF_ORDER)


def initial_state() -> list[float]:
    """The state of a regulator before its first call: nothing latched, stale, stamped or changed."""
    return [0.0] * len(STATE)


def pack(regulator: PressureRegulator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(state, params, counters, applied) of `regulator` as it is now, as float64 / int64 arrays (copies)."""
    return regulator.kernel_arrays()


def unpack_counters(counters: Counts) -> RegulatorCounters:
    """The counters array as `RegulatorCounters`."""
    return RegulatorCounters(**{name: int(value) for name, value in zip(COUNTERS, counters, strict=True)})


@kernel_step
def out_of_window(params: Floats, stamp: float, now: float) -> int:
    """`_D_FUTURE` or `_D_TOO_OLD` if `stamp` is outside the window admitted at own time `now`, else `_D_NONE`."""
    slack = params[_TIME_SLACK]
    if not math.isfinite(stamp) or stamp > now + params[_PERIOD] + slack:
        return _D_FUTURE
    if stamp < now - params[_STALE_LIMIT] - slack:
        return _D_TOO_OLD
    return _D_NONE


@kernel_step
def admission(state: Floats, params: Floats, stamp: float, now: float) -> int:
    """Why a setpoint stamped `stamp` is refused at own time `now` (`_D_NONE`: its stamp is fine): out of
    the window, or not after the last accepted stamp (a duplicate or reordered one)."""
    refused = out_of_window(params, stamp, now)
    if refused != _D_NONE:
        return refused
    if state[_HAS_LAST_STAMP] != 0.0 and stamp <= state[_LAST_STAMP]:
        return _D_OUT_OF_ORDER
    return _D_NONE


@kernel_step
def refusal(state: Floats, params: Floats, applied: Floats, setpoint: Floats, stamp: float, now: float) -> int:
    """Why `apply` refuses a setpoint (`_D_NONE`: it is taken): latched, wrong length, a NaN or infinite
    value, then its stamp (`admission`), in that order."""
    if state[_LATCHED] != 0.0:
        return _D_LATCHED
    if len(setpoint) != len(applied):
        return _D_WRONG_LENGTH
    for i in range(len(setpoint)):
        if not math.isfinite(setpoint[i]):
            return _D_NONFINITE
    return admission(state, params, stamp, now)


@kernel_step
def hold_safe(state: Floats, params: Floats, applied: Floats, now: float) -> None:
    """Every chamber to the safe pressure now (never slew-limited); `last_change` moves if one changed."""
    safe = params[_SAFE]  # finite (Limits: inside the pressure range)
    changed = False
    for i in range(len(applied)):
        changed |= safe != applied[i]
        applied[i] = safe
    if state[_HAS_LAST_CHANGE] == 0.0 or changed:
        state[_HAS_LAST_CHANGE], state[_LAST_CHANGE] = 1.0, now


@kernel_step
def max_step(state: Floats, params: Floats, now: float) -> float:
    """The largest change [Pa] this call may make: the slew rate times the own time since the last
    change, that time in [0, period] (a burst of messages shares one period's budget)."""
    period = params[_PERIOD]
    elapsed = period if state[_HAS_LAST_CHANGE] == 0.0 else now - state[_LAST_CHANGE]
    elapsed = 0.0 if elapsed < 0.0 else elapsed  # max(elapsed, 0.0)
    return params[_SLEW] * (period if period < elapsed else elapsed)  # * min(elapsed, period)


@kernel_step
def limited(value: float, previous: float, low: float, high: float, step: float) -> tuple[float, float]:
    """(`value` clamped to [low, high], that moved at most `step` from `previous`)."""
    clamped = low if low > value else value  # max(value, low)
    clamped = high if high < clamped else clamped  # min(.., high)
    floor, ceiling = previous - step, previous + step
    bounded = floor if floor > clamped else clamped  # max(clamped, previous - step)
    return clamped, (ceiling if ceiling < bounded else bounded)  # min(.., previous + step)


@kernel_step
def take(state: Floats, params: Floats, counters: Counts, applied: Floats, setpoint: Floats, now: float) -> None:
    """An admitted setpoint, clamped and slew-limited, becomes the output (counted: clipped, slewed)."""
    low, high, step = params[_LOW], params[_HIGH], max_step(state, params, now)
    clipped = slewed = False
    finite = True
    for i in range(len(applied)):
        clamped, bounded = limited(setpoint[i], applied[i], low, high, step)
        clipped |= clamped != setpoint[i]
        slewed |= bounded != clamped
        finite &= math.isfinite(bounded)
    counters[_CLIPPED] += clipped
    counters[_SLEW_LIMITED] += slewed
    counters[_ACCEPTED] += 1
    state[_DECISION] = _D_ACCEPTED
    if not finite:  # defensive: never let NaN out
        hold_safe(state, params, applied, now)
        return
    changed = False
    for i in range(len(applied)):
        bounded = limited(setpoint[i], applied[i], low, high, step)[1]
        changed |= bounded != applied[i]
        applied[i] = bounded
    if state[_HAS_LAST_CHANGE] == 0.0 or changed:
        state[_HAS_LAST_CHANGE], state[_LAST_CHANGE] = 1.0, now


def regulator_apply(
    state: Floats, params: Floats, counters: Counts, applied: Floats, setpoint: Floats, stamp: float, now: float
) -> None:
    """`PressureRegulator.apply(setpoint, stamp, now)`: refused (counted, the output kept) or taken;
    `applied` (the output) is updated in place, `state[decision]` says which."""
    refused = refusal(state, params, applied, setpoint, stamp, now)
    if refused != _D_NONE:
        state[_DECISION] = refused
        counters[_REFUSAL_COUNTER[refused]] += 1
        return
    state[_HAS_LAST_STAMP], state[_LAST_STAMP] = 1.0, stamp
    state[_HAS_FRESH], state[_FRESH] = 1.0, now
    state[_STALE] = 0.0
    take(state, params, counters, applied, setpoint, now)


def regulator_check_stale(state: Floats, params: Floats, counters: Counts, applied: Floats, now: float) -> bool:
    """`PressureRegulator.check_stale(now)`: True when the last accepted command is older than the trip
    age at `now` (or latched); then the watchdog acts: safe, hold, or latched safe. The age runs from the
    first check until a command is accepted."""
    if state[_HAS_FIRST_CHECK] == 0.0:
        state[_HAS_FIRST_CHECK], state[_FIRST_CHECK] = 1.0, now
    if state[_LATCHED] != 0.0:
        return True
    since = state[_FRESH] if state[_HAS_FRESH] != 0.0 else state[_FIRST_CHECK]
    if not now - since > params[_TRIP_AGE] + params[_TIME_SLACK]:
        return False
    if state[_STALE] == 0.0:
        counters[_STALE_EVENTS] += 1
    state[_STALE] = 1.0
    if params[_LATCH] != 0.0:  # an emergency stop: latched, then safe
        state[_LATCHED] = 1.0
    if params[_LATCH] != 0.0 or params[_ACTION_SAFE] != 0.0:
        hold_safe(state, params, applied, now)
    return True
