"""The pressure-regulator driver's core: the one place where safety limits are applied.

Order per setpoint: reject non-finite -> clamp to [p_min, p_max] -> limit slew.
The watchdog fails safe (hold or vent to the safe pressure) when setpoints go stale;
going to the safe pressure is immediate, never slew-limited. An emergency stop, and with
`watchdog.latch` a stale trip, latch the safe pressure until `reset()`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pam_interfaces.rig import Limits, Watchdog


@dataclass
class RegulatorCounters:
    """What the regulator did to its inputs, for /diagnostics."""

    accepted: int = 0
    rejected_nonfinite: int = 0
    rejected_out_of_order: int = 0
    clipped: int = 0
    slew_limited: int = 0
    stale_events: int = 0
    rejected_latched: int = 0


class PressureRegulator:
    """Limits setpoints and watches their freshness; arrays in, arrays out, times in s."""

    def __init__(self, limits: Limits, watchdog: Watchdog, chambers: int, period_s: float) -> None:
        self.limits = limits
        self.watchdog = watchdog
        self.period_s = period_s
        self.applied = np.full(chambers, limits.safe_pressure_pa)
        self.counters = RegulatorCounters()
        self.stale = False
        self._last_setpoint_s: float | None = None
        self._last_applied_s: float | None = None
        self._first_tick_s: float | None = None
        self.latched: str | None = None  # why the output is held safe until reset()

    def emergency_stop(self, t_s: float, reason: str = "emergency stop") -> np.ndarray:
        """Safe pressure now, and latched: no setpoint is applied until `reset()`."""
        self.latched = reason
        return self._set(np.full_like(self.applied, self.limits.safe_pressure_pa), t_s)

    def reset(self) -> str | None:
        """Clear a latched stop; returns what was latched. Setpoints slew from the safe pressure."""
        was, self.latched = self.latched, None
        self._last_setpoint_s = None
        return was

    def apply(self, setpoint_pa: np.ndarray, t_s: float) -> np.ndarray:
        """The pressures let through for a setpoint stamped `t_s`.

        Element-wise Python on purpose: a handful of chambers, called every period, where
        numpy's per-call overhead would dominate.
        """
        if self.latched is not None:
            self.counters.rejected_latched += 1
            return self.applied.copy()
        values = [float(v) for v in np.ravel(setpoint_pa)]
        if len(values) != len(self.applied) or not all(math.isfinite(v) for v in values):
            self.counters.rejected_nonfinite += 1
            return self.applied.copy()
        if self._last_setpoint_s is not None and t_s < self._last_setpoint_s:
            self.counters.rejected_out_of_order += 1
            return self.applied.copy()
        self._last_setpoint_s = t_s
        self.stale = False
        low, high = self.limits.pressure_min_pa, self.limits.pressure_max_pa
        elapsed = self.period_s if self._last_applied_s is None else t_s - self._last_applied_s
        max_step = self.limits.pressure_slew_pa_per_s * max(elapsed, 0.0)
        clipped = slewed = False
        limited = []
        for value, previous in zip(values, self.applied.tolist(), strict=True):
            clamped = min(max(value, low), high)
            clipped |= clamped != value
            bounded = min(max(clamped, previous - max_step), previous + max_step)
            slewed |= bounded != clamped
            limited.append(bounded)
        self.counters.clipped += clipped
        self.counters.slew_limited += slewed
        self.counters.accepted += 1
        return self._set(np.array(limited), t_s)

    def check_stale(self, t_s: float) -> bool:
        """True when no setpoint came for `stale_periods` periods before `t_s`; then fail safe."""
        if self._first_tick_s is None:
            self._first_tick_s = t_s
        if self.latched is not None:
            return True
        since = self._last_setpoint_s if self._last_setpoint_s is not None else self._first_tick_s
        limit = self.watchdog.stale_periods * self.period_s
        if t_s - since > limit * (1.0 + 1e-9):
            if not self.stale:
                self.counters.stale_events += 1
            self.stale = True
            if self.watchdog.latch:
                self.emergency_stop(t_s, "stale setpoints (latched)")
                return True
            if self.watchdog.stale_action == "safe":
                self._set(np.full_like(self.applied, self.limits.safe_pressure_pa), t_s)
            return True
        return False

    def _set(self, pressures: np.ndarray, t_s: float) -> np.ndarray:
        if not all(math.isfinite(p) for p in pressures):  # defensive: never let NaN out
            pressures = np.full_like(self.applied, self.limits.safe_pressure_pa)
        self.applied = pressures
        self._last_applied_s = t_s
        return pressures.copy()
