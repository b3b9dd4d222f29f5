"""The regulator's kernel compiled (`pam_control.regulator_kernel`, as the compiled loop runs it) against
`PressureRegulator` on both paths (the same functions as plain Python on lists, and the object's own
compiled calls on its arrays).

Both are driven through the same calls, covering every decision of `apply` and `check_stale`;
after each call the output and the whole state (bit for bit), the decision and every counter must agree.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from pam_control import regulator_kernel as rk
from pam_control.compiled import compiled, kernel_override
from pam_control.regulator import PressureRegulator
from pam_control.regulator_kernel import RegulatorCounters
from pam_interfaces.rig import read_rig_file, rig_section
from test.conftest import CONFIG

PERIOD = 0.002
SAFE = 1.0e5


def test_the_index_constants_follow_the_layouts() -> None:
    assert tuple(f.name for f in dataclasses.fields(RegulatorCounters)) == rk.COUNTERS
    state = ("latched", "stale", "has_last_stamp", "last_stamp", "has_fresh_since", "fresh_since")
    state += ("has_last_change", "last_change", "has_first_check", "first_check", "decision")
    assert [rk.STATE.index(name) for name in state] == [
        rk._LATCHED,
        rk._STALE,
        rk._HAS_LAST_STAMP,
        rk._LAST_STAMP,
        rk._HAS_FRESH,
        rk._FRESH,
        rk._HAS_LAST_CHANGE,
        rk._LAST_CHANGE,
        rk._HAS_FIRST_CHECK,
        rk._FIRST_CHECK,
        rk._DECISION,
    ]
    params = ("period", "stale_limit", "trip_age", "pressure_min", "pressure_max", "slew", "safe", "latch")
    assert [rk.PARAMS.index(n) for n in (*params, "action_safe", "time_slack")] == list(range(10))
    assert (rk._ACTION_SAFE, rk._TIME_SLACK) == (8, 9)
    counters = ("accepted", "rejected_nonfinite", "rejected_wrong_length", "rejected_out_of_order")
    counters += ("rejected_future", "rejected_too_old", "clipped", "slew_limited", "stale_events", "rejected_latched")
    assert [rk.COUNTERS.index(n) for n in counters] == list(range(10))
    decisions = ("none", "accepted", "latched", "wrong_length", "nonfinite", "future", "too_old", "out_of_order")
    assert [rk.DECISIONS.index(n) for n in decisions] == [
        rk._D_NONE,
        rk._D_ACCEPTED,
        rk._D_LATCHED,
        rk._D_WRONG_LENGTH,
        rk._D_NONFINITE,
        rk._D_FUTURE,
        rk._D_TOO_OLD,
        rk._D_OUT_OF_ORDER,
    ]


def _regulator(stale_action: str, latch: bool, path: str = "python") -> PressureRegulator:
    """The regulator object on `path`: `python` (the kernel's functions as plain Python on lists, the
    comparison this module is for) or `numba` (the object's own compiled calls on its arrays)."""
    rig = rig_section(read_rig_file(CONFIG / "single_pam_horizontal.yaml"))
    limits = dataclasses.replace(rig.limits, pressure_max_pa=6.0e5, pressure_slew_pa_per_s=3.0e6, safe_pressure_pa=SAFE)
    watchdog = dataclasses.replace(rig.watchdog, stale_periods=1, stale_action=stale_action, latch=latch)
    with kernel_override(path):
        regulator = PressureRegulator(limits, watchdog, 2, PERIOD)
    assert regulator.compiled == (path == "numba")
    return regulator


def _calls() -> list[tuple]:
    """(kind, now, setpoint, stamp): every decision path, then a stale stretch, then commands again."""
    t = [k * 2_000_000 / 1_000_000_000 for k in range(20)]  # the in-process loop's tick times
    calls: list[tuple] = [("check", t[0], None, None)]
    calls.append(("apply", t[0], [2.0e5, 0.5e5], t[0]))  # slew-limited both ways from the safe 1e5
    calls.append(("apply", t[0], [2.0e5, 0.5e5], t[0]))  # the same stamp again: out of order
    calls += [("check", t[1], None, None), ("apply", t[1], [7.0e5, -1.0e3], t[1])]  # clipped high and low, slewed
    calls.append(("apply", t[1], [math.nan, 1.0e5], t[1] + 1e-4))  # NaN from the law: nonfinite
    calls.append(("apply", t[1], [math.inf, 1.0e5], t[1] + 1e-4))  # inf: nonfinite
    calls.append(("apply", t[1], [1.0e5], t[1] + 1e-4))  # one value for two chambers: wrong length
    calls.append(("apply", t[1], [1.0e5, 1.0e5], t[1] + 0.01))  # stamped past now + period: future
    calls.append(("apply", t[1], [1.0e5, 1.0e5], math.nan))  # a NaN stamp: future
    calls.append(("apply", t[1], [1.0e5, 1.0e5], t[1] - 0.01))  # older than the stale limit: too old
    calls += [("check", t[2], None, None), ("apply", t[2], [1.0e5 + 1.0, 1.0e5], t[2])]  # small step, not slewed
    calls += [("check", t[3], None, None), ("apply", t[3], [1.0e5 + 1.0, 1.0e5], t[3])]  # unchanged output
    for k in range(4, 9):  # the law sends NaN: the watchdog trips after one period and stays tripped
        calls += [("check", t[k], None, None), ("apply", t[k], [math.nan, math.nan], t[k])]
    for k in range(9, 13):  # good commands again (rejected while latched)
        calls += [("check", t[k], None, None), ("apply", t[k], [3.0e5, 0.0], t[k])]
    return calls


def _late_start_calls() -> list[tuple]:
    """A run starting at t = 0.5 s whose law sends NaN first: the watchdog trips before any command
    (its age from the first check, the safe output's change time set though unchanged), then a command
    on the trip's tick (no slew budget left), late and reordered stamps, both window edges, too long."""
    t = [0.5 + k * 2_000_000 / 1_000_000_000 for k in range(10)]
    calls: list[tuple] = []
    for k in range(3):  # trips at t[2]: 2 periods after the first check
        calls += [("check", t[k], None, None), ("apply", t[k], [math.nan, 0.5e5], t[k])]
    calls.append(("apply", t[2], [2.0e5, 0.5e5], t[2]))  # on the trip's tick: the output may not move yet
    calls.append(("check", t[3], None, None))
    calls.append(("apply", t[3], [2.0e5, 0.5e5], t[3] - 0.001))  # late, inside the stale limit: taken
    calls.append(("apply", t[3], [2.1e5, 0.5e5], t[3] - 0.0005))  # after that stamp, before now: taken
    calls.append(("check", t[4], None, None))  # the age runs from t[3] (own clock), not from the stamp
    calls.append(("apply", t[4], [2.2e5, 0.5e5], t[4] - PERIOD - 0.5e-6))  # at the stale limit, in the slack
    calls.append(("apply", t[4], [2.3e5, 0.5e5], t[4] + PERIOD + 0.5e-6))  # a period ahead, in the slack
    calls.append(("apply", t[5], [1.0e5, 1.0e5, 1.0e5], t[5] + 0.001))  # three values for two chambers
    for k in range(6, 10):
        calls += [("check", t[k], None, None), ("apply", t[k], [3.0e5, 0.0], t[k])]
    return calls


def _drive(regulator: PressureRegulator, calls: list[tuple]) -> tuple[set[str], list[bool]]:
    """Each call on the regulator and on its packed arrays by the compiled kernel; after each, the two
    compared exactly."""
    state, params, counters, applied = rk.pack(regulator)
    check, apply = compiled(rk.regulator_check_stale), compiled(rk.regulator_apply)
    decisions, stale_returns = set(), []
    for kind, now, setpoint, stamp in calls:
        if kind == "check":
            expected = regulator.check_stale(now)
            assert check(state, params, counters, applied, now) == expected
            stale_returns.append(expected)
        else:
            regulator.apply(np.array(setpoint, dtype=float), stamp, now)
            apply(state, params, counters, applied, np.array(setpoint, dtype=float), stamp, now)
            decisions.add(regulator.decision)
            assert rk.DECISIONS[int(state[rk._DECISION])] == regulator.decision
        assert np.array_equal(applied.view(np.uint64), regulator.applied.view(np.uint64)), (kind, now, setpoint)
        assert np.array_equal(state.view(np.uint64), regulator.kernel_arrays()[0].view(np.uint64)), (kind, now)
        assert rk.unpack_counters(counters) == regulator.counters
        assert bool(state[rk._STALE]) == regulator.stale
        assert bool(state[rk._LATCHED]) == (regulator.latched is not None)
    return decisions, stale_returns


WATCHDOGS = [("safe", False), ("hold", False), ("safe", True), ("hold", True)]  # latched: safe whatever the action


@pytest.mark.parametrize("path", ["python", "numba"])
@pytest.mark.parametrize(("stale_action", "latch"), WATCHDOGS)
def test_the_copy_decides_as_the_regulator_on_every_path(stale_action: str, latch: bool, path: str) -> None:
    regulator = _regulator(stale_action, latch, path)
    decisions, stale_returns = _drive(regulator, _calls())
    c = regulator.counters
    assert decisions >= {"accepted", "out_of_order", "nonfinite", "wrong_length", "future", "too_old"}
    assert c.clipped >= 1 and c.slew_limited >= 2 and c.stale_events == 1 and any(stale_returns)
    if latch:
        # tripped at tick 5 (last accepted at tick 3): the NaN of ticks 5-8 and the 4 good commands after
        assert regulator.latched is not None and c.rejected_latched == 8 and "latched" in decisions
        assert np.array_equal(regulator.applied, [SAFE, SAFE])
    elif stale_action == "safe":  # back from safe, slew-limited
        assert regulator.latched is None and c.rejected_latched == 0 and not regulator.stale
        assert regulator.applied[0] > SAFE and regulator.applied[1] < SAFE
    else:  # hold: the stale stretch kept the last output
        assert regulator.latched is None and c.stale_events == 1


@pytest.mark.parametrize("path", ["python", "numba"])
@pytest.mark.parametrize(("stale_action", "latch"), WATCHDOGS)
def test_the_copy_decides_as_the_regulator_from_a_late_start(stale_action: str, latch: bool, path: str) -> None:
    regulator = _regulator(stale_action, latch, path)
    decisions, stale_returns = _drive(regulator, _late_start_calls())
    c = regulator.counters
    assert stale_returns[:3] == [False, False, True] and c.stale_events >= 1
    if latch:  # tripped at the third tick, before its NaN: every later command refused, the output safe
        assert c.rejected_nonfinite == 2 and c.accepted == 0 and c.rejected_latched == 11
        assert np.array_equal(regulator.applied, [SAFE, SAFE])
        return
    # the command on the trip's tick, the late, the reordered and both edge stamps, 4 good ones; 3 values refused
    assert c.rejected_nonfinite == 3 and c.accepted == 9 and c.rejected_wrong_length == 1
    assert "out_of_order" not in decisions
    assert c.rejected_future == c.rejected_too_old == 0 and not regulator.stale


@pytest.mark.slow
def test_only_the_regulator_and_the_compiled_loop_import_the_kernel() -> None:
    """The kernel serves `PressureRegulator` and `pam_loop.fastloop` only: a node, the DAQ bridge or any
    other module of the project that called it would apply limits outside `PressureRegulator`."""
    root = Path(rk.__file__).resolve().parents[1]
    importers, modules = [], 0
    for path in sorted(root.glob("pam_*/**/*.py")):
        modules += 1
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [f"{node.module}.{alias.name}" for alias in node.names] + [node.module or ""]
            else:
                continue
            if "pam_control.regulator_kernel" in names:
                importers.append(path.relative_to(root).as_posix())
    assert sorted(set(importers)) == ["pam_control/regulator.py", "pam_loop/fastloop.py"] and modules > 50
