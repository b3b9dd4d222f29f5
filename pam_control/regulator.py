"""The pressure-regulator driver's core: the one place where safety limits are applied.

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

import math
from dataclasses import dataclass

import numpy as np

from pam_interfaces.rig import Limits, Watchdog

TIME_SLACK_S = 1e-6  # on time comparisons: stamps are integer ns as float s (wall epochs: 0.24 us resolution)


@dataclass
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
        self.applied = np.full(chambers, limits.safe_pressure_pa)
        self.counters = RegulatorCounters()
        self.stale = False
        self.decision = "none"  # what the last `apply` did: accepted, or the rejection's reason
        self._last_stamp_s: float | None = None  # stamp of the last accepted setpoint
        self._fresh_since_s: float | None = None  # own clock: when the last accepted command was current
        self._last_change_s: float | None = None  # own clock: when `applied` last changed
        self._first_check_s: float | None = None
        self.latched: str | None = None  # why the output is held safe until reset(): the first stop's reason
        self._later_stops = 0  # stops while latched
        self._last_later_stop = ""  # the reason of the last of them

    def emergency_stop(self, now_s: float, reason: str = "emergency stop") -> np.ndarray:
        """Safe pressure now, and latched: no setpoint is applied until `reset()`.

        A stop while latched keeps the first reason, the one that made the rig safe (a later stop,
        a stray's flood among them, overwrote it, so the reset's answer and /diagnostics named only the
        last) and counts the later ones (`latched_summary`)."""
        if self.latched is None:
            self.latched = reason
        else:
            self._later_stops += 1
            self._last_later_stop = reason
        return self._set(np.full_like(self.applied, self.limits.safe_pressure_pa), now_s)

    def latched_summary(self) -> str | None:
        """What is latched: the first stop's reason, then how many stops came after it and the last one."""
        if self.latched is None or not self._later_stops:
            return self.latched
        return f"{self.latched}; then {self._later_stops} more stops, the last: {self._last_later_stop}"

    def reset(self, now_s: float | None = None) -> str | None:
        """Clear a latched stop at own time `now_s`; returns what was latched. Setpoints slew from the
        safe pressure.

        A cleared stop restarts the watchdog's age at `now_s`: while latched no command could be
        accepted, so the last accepted one is as old as the stop, and the first check after the reset
        tripped at once. In lockstep that trip published the safe pressure on the next state before the
        controller's answer to it, the plant went on without the controller, and a controller slower
        than the plant-regulator round trip never got back into the window (a CI run: only watchdog
        pressures for the last 3.6 s). The restart weakens nothing: the output is the safe pressure
        when the latch clears, and stays so until a command is accepted. Nothing latched: nothing is
        restarted (else a stray's repeated resets would keep a dead controller's watchdog from tripping).
        `now_s=None` (the node in realtime): nothing is restarted, the first check trips and the hold is
        published every check as before (a restart left the applied stream silent for 1.5-2 periods).
        """
        was, self.latched = self.latched_summary(), None
        self._later_stops, self._last_later_stop = 0, ""
        self._last_stamp_s = None
        if was is not None and now_s is not None:
            self._fresh_since_s = now_s
            self.stale = False
        return was

    def hand_over(self, heard_s: float, now_s: float) -> None:
        """The controller now active last sent a good setpoint (finite, in the window) at own time
        `heard_s`: the watchdog's age runs from then if that is later than the last accepted command
        (never from the future). A refused setpoint is no sign of a controller that can drive: the
        caller passes only good ones, else the safe pressure would come later than 2 periods after the
        last good command."""
        heard = min(heard_s, now_s)
        if self._fresh_since_s is None or heard > self._fresh_since_s:
            self._fresh_since_s = heard

    def admit(self, stamp_s: float, now_s: float) -> str | None:
        """Why a setpoint stamped `stamp_s` is refused at own time `now_s` (None: its stamp is fine)."""
        refused = self.out_of_window(stamp_s, now_s)
        if refused is not None:
            return refused
        if self._last_stamp_s is not None and stamp_s <= self._last_stamp_s:
            return "out_of_order"
        return None

    def out_of_window(self, stamp_s: float, now_s: float) -> str | None:
        """`future` or `too_old` if `stamp_s` is outside the window admitted at own time `now_s`, else None
        (what a standby's setpoint must pass to count as heard: it is judged against no other sender)."""
        if not math.isfinite(stamp_s) or stamp_s > now_s + self.period_s + TIME_SLACK_S:
            return "future"
        if stamp_s < now_s - self.stale_limit_s - TIME_SLACK_S:
            return "too_old"
        return None

    def apply(self, setpoint_pa: np.ndarray, stamp_s: float, now_s: float | None = None) -> np.ndarray:
        """The pressures let through for a setpoint stamped `stamp_s`, judged at own time `now_s`.

        `now_s=None` only where the caller's clock is the stamp itself (the in-process loop).
        `self.decision` says what happened. Element-wise Python on purpose: a handful of
        chambers, called every period, where numpy's per-call overhead would dominate.
        """
        now = stamp_s if now_s is None else now_s
        if self.latched is not None:
            return self._reject("latched")
        if type(setpoint_pa) is np.ndarray and setpoint_pa.dtype == np.float64:
            values = setpoint_pa.ravel().tolist()  # the same Python floats, without a float() per element
        else:
            values = [float(v) for v in np.ravel(setpoint_pa)]
        if len(values) != len(self.applied):
            return self._reject("wrong_length")
        if not all(math.isfinite(v) for v in values):
            return self._reject("nonfinite")
        refused = self.admit(stamp_s, now)
        if refused is not None:
            return self._reject(refused)
        self._last_stamp_s = stamp_s
        self._fresh_since_s = now
        self.stale = False
        low, high = self.limits.pressure_min_pa, self.limits.pressure_max_pa
        elapsed = self.period_s if self._last_change_s is None else now - self._last_change_s
        max_step = self.limits.pressure_slew_pa_per_s * min(max(elapsed, 0.0), self.period_s)
        clipped = slewed = False
        limited = []
        previous_applied = self.applied.tolist()
        for value, previous in zip(values, previous_applied, strict=True):
            clamped = min(max(value, low), high)
            clipped |= clamped != value
            bounded = min(max(clamped, previous - max_step), previous + max_step)
            slewed |= bounded != clamped
            limited.append(bounded)
        counters = self.counters
        counters.clipped += clipped
        counters.slew_limited += slewed
        counters.accepted += 1
        self.decision = "accepted"
        return self._set_floats(limited, previous_applied, now)

    def apply_closed(self, setpoint_pa: np.ndarray, stamp_s: float, now_s: float) -> np.ndarray:
        """`apply` for a tick whose pressure is already out (lockstep: closed as held, watchdog or stop):
        judged and counted the same (stamp order, watchdog age: a controller a tick behind catches up),
        but the output stays the pressure the plant has. Taken, it slewed the output to a value the
        plant never had, and the next command slewed on from there: 0 -> 60 kPa in one period with a
        30 kPa step (test/test_held_ticks.py)."""
        applied, last_change = self.applied, self._last_change_s
        result = self.apply(setpoint_pa, stamp_s, now_s)
        if self.decision == "accepted":
            self.applied, self._last_change_s = applied, last_change
            return applied.copy()
        return result

    def check_stale(self, now_s: float) -> bool:
        """True when the last accepted command is older than `stale_periods` periods at `now_s`; then fail safe."""
        if self._first_check_s is None:
            self._first_check_s = now_s
        if self.latched is not None:
            return True
        since = self._fresh_since_s if self._fresh_since_s is not None else self._first_check_s
        if now_s - since > self.trip_age_s + TIME_SLACK_S:
            if not self.stale:
                self.counters.stale_events += 1
            self.stale = True
            if self.watchdog.latch:
                self.emergency_stop(now_s, "stale setpoints (latched)")
                return True
            if self.watchdog.stale_action == "safe":
                self._set(np.full_like(self.applied, self.limits.safe_pressure_pa), now_s)
            return True
        return False

    def _reject(self, reason: str) -> np.ndarray:
        self.decision = reason
        counter = "rejected_" + reason
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        return self.applied.copy()

    def _set_floats(self, pressures: list[float], applied: list[float], now_s: float) -> np.ndarray:
        """`_set` for `apply`'s list of floats, `applied` being `self.applied` as a list: the same checks
        on Python floats (list equality is `np.array_equal` here: same length, NaN never let out)."""
        if not all(map(math.isfinite, pressures)):  # defensive: never let NaN out
            return self._set(np.array(pressures), now_s)
        if self._last_change_s is None or pressures != applied:
            self._last_change_s = now_s
        self.applied = np.array(pressures)
        return np.array(pressures)

    def _set(self, pressures: np.ndarray, now_s: float) -> np.ndarray:
        if not all(math.isfinite(p) for p in pressures):  # defensive: never let NaN out
            pressures = np.full_like(self.applied, self.limits.safe_pressure_pa)
        if self._last_change_s is None or not np.array_equal(pressures, self.applied):
            self._last_change_s = now_s
        self.applied = pressures
        return pressures.copy()
