"""The pressure-regulator driver's core: the one place where safety limits are applied.

The object keeps its state in the arrays of `pam_control.regulator_kernel` and runs that module's
`regulator_apply` and `regulator_check_stale`, the functions the compiled in-process loop inlines:
the equations live there, this class adds the clock-free parts (why it latched, reset, hand-over)
and the numpy face. On the numba path (`pam_control.compiled`, chosen when the regulator is built)
the two run compiled on float64 arrays, one call each per tick (1.4 us for both against 4.2 us as
Python, 2-core AMD EPYC); on the Python path they run as plain Python on lists. The same bits either
way (test_regulator_kernel).

Time is the regulator's OWN clock (`now_s`): the tick it is serving in lockstep, its
receive time in realtime. A sender's stamp is only checked against it, never trusted:

- admit: a setpoint stamped more than one period after `now_s` (the future), older than
  the stale limit (`stale_periods` periods before `now_s`), or not after the last accepted
  stamp (a duplicate or reordered one) is rejected and counted; a rejected stamp is not
  remembered, so one bad stamp never locks out later good ones;
- values: wrong-length (`rejected_wrong_length`) or non-finite (`rejected_nonfinite`) setpoints
  are rejected, the rest clamped to
  [pressure_min_pa, pressure_max_pa];
- slew: the change is at most `pressure_slew_pa_per_s` x the regulator's own time since
  its last change, capped at one period (so no step is ever larger than slew x period,
  whatever the stamps say, and a burst of messages shares one period's budget). A late
  setpoint (within the stale limit) is taken: in lockstep that lets a controller that fell a
  tick behind the watchdog catch up;
- watchdog: the age of the last accepted command is measured on the own clock (from its
  acceptance), so it trips whatever the stamps say; stale =
  older than `stale_periods` periods at a check, with checks every period, so the safe
  pressure is applied within `stale_periods + 1` periods of the last good command (the
  promise: 2; `pam_interfaces.rig.Watchdog` bounds `stale_periods`). When the fallback takes
  over a stale controller (lockstep), `hand_over` restarts that age from the fallback's last
  good setpoint (finite, stamped inside the window), never from a refused one: the watchdog
  watches the controller now active, so a live fallback's first command is not preceded by a
  safe-pressure tick (in lockstep that tick would release the plant ahead of the fallback, and
  the run would depend on which message won the race). The price: a fallback that dies one
  tick after the controller it replaces is safe 2 periods after its last setpoint, 3 after the
  last applied command.
Going to the safe pressure is immediate, never slew-limited. An emergency stop, and with
`watchdog.latch` a stale trip, latch the safe pressure until `reset()`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from pam_control import regulator_kernel as kernel
from pam_control.compiled import compiled, kernel_path
from pam_control.regulator_kernel import RegulatorCounters
from pam_interfaces.rig import Limits, Watchdog

TIME_SLACK_S = 1e-6  # on time comparisons: stamps are integer ns as float s (wall epochs: 0.24 us resolution)
LATCHED_STALE = "stale setpoints (latched)"  # the reason a latching watchdog's trip gives
_FLOAT64 = np.dtype(np.float64)
_NO_VALUES = np.empty(0)  # a latched regulator's setpoint on the compiled path: refused unread

__all__ = ["TIME_SLACK_S", "PressureRegulator", "RegulatorCounters"]


class PressureRegulator:
    """Limits setpoints and watches their freshness; arrays in, arrays out, times in s."""

    def __init__(
        self, limits: Limits, watchdog: Watchdog, chambers: int, period_s: float, *, check_period_s: float | None = None
    ) -> None:
        """`check_period_s`: how often `check_stale` is called (default: every period, as in lockstep).
        The trip age is (stale_periods + 1) periods minus one check period, so the safe pressure comes
        within stale_periods + 1 periods of the last good command whatever the check rate; checking
        faster (realtime: every half period) lets a command be up to that much late without a trip."""
        self.limits = limits
        self.watchdog = watchdog
        self.period_s = period_s
        self.stale_limit_s = watchdog.stale_periods * period_s
        check = period_s if check_period_s is None else min(check_period_s, period_s)
        self.trip_age_s = self.stale_limit_s + period_s - check
        settings = {
            "period": period_s,
            "stale_limit": self.stale_limit_s,
            "trip_age": self.trip_age_s,
            "pressure_min": limits.pressure_min_pa,
            "pressure_max": limits.pressure_max_pa,
            "slew": limits.pressure_slew_pa_per_s,
            "safe": limits.safe_pressure_pa,
            "latch": float(watchdog.latch),
            "action_safe": float(watchdog.stale_action == "safe"),
            "time_slack": TIME_SLACK_S,  # read now (a test patches it)
        }
        # the kernel's arrays, as lists: indexed from Python, a list is 3x faster than a numpy array
        self._state: Any = kernel.initial_state()
        self._params: Any = [float(settings[name]) for name in kernel.PARAMS]
        self._counters: Any = [0] * len(kernel.COUNTERS)
        self._applied: Any = [float(limits.safe_pressure_pa)] * chambers
        self._apply: Callable[..., None] = kernel.regulator_apply
        self._check_stale: Callable[..., bool] = kernel.regulator_check_stale
        self.compiled = kernel_path() == "numba"
        if self.compiled:
            self._compile()
        self._latched: str | None = None  # why the output is held safe until reset(): the first stop's reason
        self._later_stops = 0  # stops while latched
        self._last_later_stop = ""  # the reason of the last of them

    def _compile(self) -> None:
        """The kernel's arrays as float64 / int64 numpy arrays and its two functions compiled, called once
        on copies here: numba loads their machine code at a signature's first call (30-100 ms), which
        must not fall on a realtime loop's first ticks (`pam_sim.kernels` WARM_UP)."""
        self._state, self._params, self._counters, self._applied = self.kernel_arrays()
        self._apply = compiled(kernel.regulator_apply)
        self._check_stale = compiled(kernel.regulator_check_stale)
        state, counters, applied = self._state.copy(), self._counters.copy(), self._applied.copy()
        self._check_stale(state, self._params, counters, applied, 0.0)
        self._apply(state, self._params, counters, applied, applied.copy(), 0.0, 0.0)

    @property
    def applied(self) -> np.ndarray:
        """The pressures let through now [Pa], one per chamber (a copy)."""
        return np.array(self._applied)

    @property
    def stale(self) -> bool:
        """The watchdog has tripped and no command was accepted since."""
        return bool(self._state[kernel._STALE] != 0.0)

    @property
    def latched(self) -> str | None:
        """Why the output is held safe until `reset()` (the first stop's reason), or None."""
        return self._latched

    @property
    def accepted(self) -> bool:
        """The last `apply` let its setpoint through (the loop's per-tick question, without `decision`'s name)."""
        return bool(self._state[kernel._DECISION] == kernel._D_ACCEPTED)

    @property
    def decision(self) -> str:
        """What the last `apply` did: `accepted`, or the refusal's reason (`none` before the first)."""
        return kernel.DECISIONS[int(self._state[kernel._DECISION])]

    @property
    def counters(self) -> RegulatorCounters:
        """What the regulator did to its inputs so far (a copy)."""
        return kernel.unpack_counters(self._counters)

    @counters.setter
    def counters(self, counters: RegulatorCounters) -> None:
        self._counters[:] = [int(getattr(counters, name)) for name in kernel.COUNTERS]

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(state, params, counters, applied) as the compiled loop takes them: float64 / int64 copies."""
        return (
            np.array(self._state, dtype=float),
            np.array(self._params, dtype=float),
            np.array(self._counters, dtype=np.int64),
            np.array(self._applied, dtype=float),
        )

    def emergency_stop(self, now_s: float, reason: str = "emergency stop") -> np.ndarray:
        """Safe pressure now, and latched: no setpoint is applied until `reset()`.

        A stop while latched keeps the first reason, the one that made the rig safe, and counts the
        later ones (`latched_summary`)."""
        if self._latched is None:
            self._latched = reason
        else:
            self._later_stops += 1
            self._last_later_stop = reason
        self._state[kernel._LATCHED] = 1.0
        kernel.hold_safe(self._state, self._params, self._applied, now_s)
        return np.array(self._applied)

    def latched_summary(self) -> str | None:
        """What is latched: the first stop's reason, then how many stops came after it and the last one."""
        if self._latched is None or not self._later_stops:
            return self._latched
        return f"{self._latched}; then {self._later_stops} more stops, the last: {self._last_later_stop}"

    def reset(self, now_s: float | None = None) -> str | None:
        """Clear a latched stop at own time `now_s`; returns what was latched. Setpoints slew from the
        safe pressure.

        A cleared stop restarts the watchdog's age at `now_s`: while latched no command could be
        accepted, so the last accepted one is as old as the stop, and the first check after the reset
        would trip at once. In lockstep that trip would publish the safe pressure on the next state
        before the controller's answer to it, and a controller slower than the plant-regulator round
        trip would never get back into the window. The restart weakens nothing: the output is the safe
        pressure when the latch clears, and stays so until a command is accepted. Nothing latched:
        nothing is restarted (else a stray's repeated resets would keep a dead controller's watchdog
        from tripping). `now_s=None` (the node in realtime): nothing is restarted, the first check
        trips and the hold is published every check (a restart would leave the applied stream silent
        for 1.5-2 periods).
        """
        was = self.latched_summary()
        self._latched, self._later_stops, self._last_later_stop = None, 0, ""
        state = self._state
        state[kernel._LATCHED] = 0.0
        state[kernel._HAS_LAST_STAMP], state[kernel._LAST_STAMP] = 0.0, 0.0
        if was is not None and now_s is not None:
            state[kernel._HAS_FRESH], state[kernel._FRESH] = 1.0, now_s
            state[kernel._STALE] = 0.0
        return was

    def hand_over(self, heard_s: float, now_s: float) -> None:
        """The controller now active last sent a good setpoint (finite, in the window) at own time
        `heard_s`: the watchdog's age runs from then if that is later than the last accepted command
        (never from the future). A refused setpoint is no sign of a controller that can drive: the
        caller passes only good ones, else the safe pressure would come later than 2 periods after the
        last good command."""
        heard = min(heard_s, now_s)
        state = self._state
        if state[kernel._HAS_FRESH] == 0.0 or heard > state[kernel._FRESH]:
            state[kernel._HAS_FRESH], state[kernel._FRESH] = 1.0, heard

    def admit(self, stamp_s: float, now_s: float) -> str | None:
        """Why a setpoint stamped `stamp_s` is refused at own time `now_s` (None: its stamp is fine)."""
        state, params = self._state, self._params
        period, stale_limit, slack = params[kernel._PERIOD], params[kernel._STALE_LIMIT], params[kernel._TIME_SLACK]
        has_last, last = state[kernel._HAS_LAST_STAMP], state[kernel._LAST_STAMP]
        refused = kernel.stamp_refusal(stamp_s, now_s, period, stale_limit, slack, has_last, last)
        return None if refused == kernel._D_NONE else kernel.DECISIONS[refused]

    def out_of_window(self, stamp_s: float, now_s: float) -> str | None:
        """`future` or `too_old` if `stamp_s` is outside the window admitted at own time `now_s`, else None
        (what a standby's setpoint must pass to count as heard: it is judged against no other sender)."""
        params = self._params
        period, stale_limit, slack = params[kernel._PERIOD], params[kernel._STALE_LIMIT], params[kernel._TIME_SLACK]
        refused = kernel.out_of_window(stamp_s, now_s, period, stale_limit, slack)
        return None if refused == kernel._D_NONE else kernel.DECISIONS[refused]

    def apply(self, setpoint_pa: np.ndarray, stamp_s: float, now_s: float | None = None) -> np.ndarray:
        """The pressures let through for a setpoint stamped `stamp_s`, judged at own time `now_s`.

        `now_s=None` only where the caller's clock is the stamp itself (the in-process loop).
        `self.decision` says what happened.
        """
        now = stamp_s if now_s is None else now_s
        values: Any
        if self._latched is not None:
            values = _NO_VALUES if self.compiled else []  # latched: refused unread
        elif self.compiled:
            values = np.asarray(setpoint_pa, dtype=float).ravel()
        elif type(setpoint_pa) is np.ndarray and setpoint_pa.dtype == _FLOAT64 and setpoint_pa.ndim == 1:
            values = setpoint_pa.tolist()  # a law's setpoint: `_floats` without its call, every tick
        else:
            values = _floats(setpoint_pa)
        self._apply(self._state, self._params, self._counters, self._applied, values, stamp_s, now)
        return np.array(self._applied)

    def apply_closed(self, setpoint_pa: np.ndarray, stamp_s: float, now_s: float) -> np.ndarray:
        """`apply` for a tick whose pressure is already out (lockstep: closed as held, watchdog or stop):
        judged and counted the same (stamp order, watchdog age: a controller a tick behind catches up),
        but the output stays the pressure the plant has. Taken, it would slew the output to a value the
        plant never had, and the next command would slew on from there (test/test_held_ticks.py)."""
        state = self._state
        applied, last_change = list(self._applied), (state[kernel._HAS_LAST_CHANGE], state[kernel._LAST_CHANGE])
        result = self.apply(setpoint_pa, stamp_s, now_s)
        if state[kernel._DECISION] == kernel._D_ACCEPTED:
            self._applied[:] = applied
            state[kernel._HAS_LAST_CHANGE], state[kernel._LAST_CHANGE] = last_change
            return np.array(applied)
        return result

    def check_stale(self, now_s: float) -> bool:
        """True when the last accepted command is older than `stale_periods` periods at `now_s`; then fail safe."""
        stale = self._check_stale(self._state, self._params, self._counters, self._applied, now_s)
        if self._latched is None and self._state[kernel._LATCHED] != 0.0:  # a latching watchdog tripped
            self._latched = LATCHED_STALE
        return stale


def _floats(values: np.ndarray) -> list[float]:
    """`values` flattened to Python floats (a float64 array: `tolist`, the same floats without a float()
    per element)."""
    if type(values) is np.ndarray and values.dtype == np.float64:
        return values.ravel().tolist()
    return [float(v) for v in np.ravel(values)]
