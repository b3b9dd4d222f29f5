"""The pressure regulator's equations, over flat arrays: the one source of every limit and of the watchdog.

`pam_control.regulator.PressureRegulator` (every node, the DAQ bridge, the Python in-process loop)
keeps its state in the arrays these functions take (Python lists there) and calls them as plain
Python; the compiled in-process loop (`pam_loop.fastloop`: at 1 kHz and >= 200x real time no Python
call per tick fits) runs them compiled by numba on float64 arrays, from `pack`. The same code on
both, so the same bits and counters: `test/pam_control/test_regulator_kernel.py` drives the object
and the compiled functions through every decision and compares them exactly. numba's `min`/`max`
make Python's comparisons, so NaN takes the same branch on both.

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


# The steps take scalars where they can: each array handed to an inlined step costs the compiled
# loop a reference count taken and dropped, atomic operations (with arrays: the tick up to 1.6x slower).


@kernel_step
def out_of_window(stamp: float, now: float, period: float, stale_limit: float, slack: float) -> int:
    """`_D_FUTURE` or `_D_TOO_OLD` if `stamp` is outside the window admitted at own time `now` (from
    `stale_limit` before `now` to one `period` after it, each edge `slack` wider), else `_D_NONE`."""
    refused = _D_NONE
    if not math.isfinite(stamp) or stamp > now + period + slack:
        refused = _D_FUTURE
    elif stamp < now - stale_limit - slack:
        refused = _D_TOO_OLD
    return refused


@kernel_step
def stamp_refusal(
    stamp: float, now: float, period: float, stale_limit: float, slack: float, has_last: float, last: float
) -> int:
    """Why a setpoint stamped `stamp` is refused at own time `now` (`_D_NONE`: its stamp is fine): out of
    the window (`out_of_window`), or not after the last accepted stamp `last` (if `has_last`): a
    duplicate or reordered one."""
    refused = out_of_window(stamp, now, period, stale_limit, slack)
    if refused == _D_NONE and has_last != 0.0 and stamp <= last:
        refused = _D_OUT_OF_ORDER
    return refused


@kernel_step
def all_finite(values: Floats) -> bool:
    """No NaN or infinity among `values`."""
    finite = True
    for i in range(len(values)):
        finite &= math.isfinite(values[i])
    return finite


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
def max_step(has_last_change: float, last_change: float, now: float, period: float, slew: float) -> float:
    """The largest change [Pa] this call may make: the slew rate times the own time since the last
    change, that time in [0, period] (a burst of messages shares one period's budget)."""
    elapsed = period if has_last_change == 0.0 else now - last_change
    return slew * min(max(elapsed, 0.0), period)


@kernel_step
def limited(value: float, previous: float, low: float, high: float, step: float) -> tuple[float, float]:
    """(`value` clamped to [low, high], that moved at most `step` from `previous`). numba's `max`/`min`
    make Python's comparisons (`max(x, m)`: m if m > x else x), so NaN takes the same branch."""
    clamped = min(max(value, low), high)
    return clamped, min(max(clamped, previous - step), previous + step)


def regulator_apply(
    state: Floats, params: Floats, counters: Counts, applied: Floats, setpoint: Floats, stamp: float, now: float
) -> None:
    """`PressureRegulator.apply(setpoint, stamp, now)`: refused (latched, wrong length, a NaN or infinite
    value, then its stamp: counted, the output kept) or taken, clamped and slew-limited (counted:
    clipped, slewed); `applied` (the output) is updated in place, `state[decision]` says which."""
    if state[_LATCHED] != 0.0:
        refused = _D_LATCHED
    elif len(setpoint) != len(applied):
        refused = _D_WRONG_LENGTH
    elif not all_finite(setpoint):
        refused = _D_NONFINITE
    else:
        period, stale_limit, slack = params[_PERIOD], params[_STALE_LIMIT], params[_TIME_SLACK]
        refused = stamp_refusal(stamp, now, period, stale_limit, slack, state[_HAS_LAST_STAMP], state[_LAST_STAMP])
    state[_DECISION] = refused if refused != _D_NONE else _D_ACCEPTED
    if refused != _D_NONE:
        counters[_REFUSAL_COUNTER[refused]] += 1
        return
    state[_HAS_LAST_STAMP], state[_LAST_STAMP] = 1.0, stamp
    state[_HAS_FRESH], state[_FRESH] = 1.0, now
    state[_STALE] = 0.0
    low, high = params[_LOW], params[_HIGH]
    step = max_step(state[_HAS_LAST_CHANGE], state[_LAST_CHANGE], now, params[_PERIOD], params[_SLEW])
    clipped = slewed = changed = False
    finite = True
    limited_values = applied.copy()  # a list's or an array's copy: one pass, one `limited` per chamber
    for i in range(len(applied)):
        clamped, bounded = limited(setpoint[i], applied[i], low, high, step)
        clipped |= clamped != setpoint[i]
        slewed |= bounded != clamped
        finite &= math.isfinite(bounded)
        changed |= bounded != applied[i]
        limited_values[i] = bounded
    counters[_CLIPPED] += clipped
    counters[_SLEW_LIMITED] += slewed
    counters[_ACCEPTED] += 1
    if not finite:  # defensive: never let NaN out
        hold_safe(state, params, applied, now)
        return
    for i in range(len(applied)):
        applied[i] = limited_values[i]
    if state[_HAS_LAST_CHANGE] == 0.0 or changed:
        state[_HAS_LAST_CHANGE], state[_LAST_CHANGE] = 1.0, now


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
