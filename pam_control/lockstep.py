"""When the regulator judges a setpoint and which pressure/applied goes out: its timing protocol (pure, no rclpy).

The regulator node (`pam_control.regulator_node`) turns its messages into plain values and feeds them
here: `setpoint(name, pressures, stamp_ns)` for a setpoint, `state(stamp_ns)` for a state of the plant
(lockstep), `watch()` on its wall timer (realtime), `stop(via)` and `reset()` for the operator. Each
returns what to do, in order: `Applied` (publish this pressure, stamped so, under this source), `Refused`
and `Late` (log them), `Switched` (log and publish the controller that drives now). The regulator core
(`pam_control.regulator.PressureRegulator`: limits, stamp window, watchdog) and the selector
(`pam_control.selector.Selector`) judge; this module decides on which clock and for which tick.

- `Lockstep` (timing mode lockstep): the own clock is the tick being served, the latest state of the
  plant. A tick has exactly one applied pressure, and every tick gets one:
  - a setpoint of the next tick that overtakes its state waits for it (at most `PENDING_MAX`) and is
    judged on that tick;
  - a tick the active controller missed (the plant held its pressure until its lockstep timeout) is
    closed on the next state with the pressure held, source `held`, so the record has no gap and the
    standby controllers (which run a tick on the applied pressure of the tick before) keep computing;
  - a setpoint that comes after its tick was closed (held, watchdog, emergency stop) is judged, so a
    controller one tick behind the watchdog catches up, but not published (`late`): the plant had
    applied the first one. It leaves the output as the plant has it (`PressureRegulator.apply_closed`);
  - a bad or refused setpoint (NaN, wrong length, latched) of the tick being served closes that tick
    with the held (safe) pressure, so the plant need not wait for its timeout;
  - the watchdog trips on the own clock; while the plant already holds the hold pressure, a tick whose
    active controller answered since the last state (an older tick: it is behind) waits for it instead
    of closing at once, else a controller slower than the plant-regulator round trip never got back
    into the admitted window. Once per accepted command: after one wait in vain
    (`waits_in_vain`) the hold is published at once again until a command of it is accepted or another
    controller takes over, so a controller answering only ticks too old to take (a constant lag,
    duplicates, a stray using a departed controller's name) cannot make every tick wait the plant's
    lockstep timeout;
  - when the fallback takes over, the watchdog watches it from its own last good setpoint
    (`PressureRegulator.hand_over`; finite and stamped inside the window: a refused one does not
    count), so a live fallback's command is the next one applied;
  - an emergency stop after this tick's pressure was out is stamped the next tick (the plant applies
    the first of a tick and ignored a second one, which a bag reader would have kept);
  - a state not newer than the tick being served (a repeat or a reordered one) moves nothing
    (`old_states`): the clock never runs back and a tick is served once.
- `Realtime`: the own clock is the wall time (injected: `wall_s`), a setpoint is judged when it arrives,
  the watchdog runs on the node's timer (`watch`) and stamps its hold with the wall time; there are no
  ticks to close or wait for and no hand-over (the watchdog runs from the last accepted command).

Stamps are integer ns (`pam_interfaces.messages.stamp_ns`), times in s, pressures in Pa.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_interfaces.messages import NS_PER_S

PENDING_MAX = 16  # lockstep: setpoints of the next tick kept until its state arrives
SAME_TIME_S = 1e-12  # a stamp within this of the own clock is the tick being served
REFUSED_CLOSE_TICK = ("nonfinite", "wrong_length", "latched")  # a bad command of the tick served closes it held


@dataclass(frozen=True)
class Applied:
    """Publish this on pressure/applied: `stamp_ns`, the pressures [Pa], and who set them (a controller's
    name, or `held`, `watchdog`, `emergency_stop` for a pressure the regulator holds itself)."""

    stamp_ns: int
    pressures: np.ndarray
    source: str


@dataclass(frozen=True)
class Refused:
    """The driving controller's setpoint stamped `stamp_s` was refused at own time `now_s`: `decision` says why."""

    name: str
    stamp_s: float
    now_s: float
    decision: str


@dataclass(frozen=True)
class Late:
    """Lockstep: a setpoint accepted for a tick already closed; judged, not published."""

    name: str
    stamp_s: float
    now_s: float


@dataclass(frozen=True)
class Switched:
    """From own time `t_s`, controller `active` drives the regulator."""

    t_s: float
    active: str


Event = Applied | Refused | Late | Switched


class _Protocol:
    """What both modes share: the selector, then the regulator core; the label of a held pressure."""

    def __init__(self, regulator: PressureRegulator, selector: Selector) -> None:
        self.regulator = regulator
        self.selector = selector
        self.standby = 0  # setpoints of a controller that does not drive now (the selector's)
        self.served_ns = -1  # the latest stamp an applied pressure was published for

    def now_s(self) -> float:
        """The own clock."""
        raise NotImplementedError

    def hold_source(self) -> str:
        """Label of a pressure the regulator holds itself: emergency_stop, watchdog, or held (a bad setpoint)."""
        latched = self.regulator.latched
        if latched is not None:
            return "watchdog" if latched.startswith("stale") else "emergency_stop"
        return "watchdog" if self.regulator.stale else "held"

    def _emit(self, stamp_ns: int, pressures: np.ndarray, source: str) -> Applied:
        self.served_ns = max(self.served_ns, stamp_ns)
        return Applied(stamp_ns, pressures.copy(), source)

    def _hold(self, stamp_ns: int) -> Applied:
        """The pressure the regulator holds now, stamped `stamp_ns`."""
        return self._emit(stamp_ns, self.regulator.applied, self.hold_source())

    def _stop(self, stamp_ns: int, now_s: float, via: str) -> Applied:
        pressures = self.regulator.emergency_stop(now_s, f"emergency stop ({via}, t={now_s:.3f} s)")
        return self._emit(stamp_ns, pressures, "emergency_stop")

    def _switches(self, t_s: float) -> list[Event]:
        """The switches due at `t_s` (own clock only: a stamp never moves the selector)."""
        if not self.selector.tick(t_s):
            return []
        self._switched(t_s)
        return [Switched(t_s, self.selector.active)]

    def _switched(self, t_s: float) -> None:
        """A new controller drives from `t_s` (lockstep: its hand-over)."""

    def _judge(self, name: str, pressures: np.ndarray, stamp_ns: int, now_s: float, closed: bool) -> Event | None:
        """Selector, then the regulator core at own time `now_s`: what to publish or log (None: a standby's).
        `closed`: the setpoint's tick already has its applied pressure (lockstep)."""
        if not self.selector.accepts(name, now_s):  # alive on the own clock (arrival)
            self.standby += 1
            return None
        stamp_s = stamp_ns / NS_PER_S
        applied = (self.regulator.apply_closed if closed else self.regulator.apply)(pressures, stamp_s, now_s)
        decision = self.regulator.decision
        if decision != "accepted":
            return Refused(name, stamp_s, now_s, decision)
        self._accepted()
        return Late(name, stamp_s, now_s) if closed else self._emit(stamp_ns, applied, name)

    def _accepted(self) -> None:
        """A command of the driving controller was accepted (lockstep: worth waiting for again)."""


class Lockstep(_Protocol):
    """The plant's ticks are the clock; one applied pressure per tick (see the module docstring)."""

    def __init__(self, regulator: PressureRegulator, selector: Selector, period_s: float) -> None:
        super().__init__(regulator, selector)
        self.period_s = period_s
        self.clock_s = 0.0  # the own clock: the tick being served [s]
        self.tick_ns: int | None = None  # the tick being served
        self.late = 0  # setpoints accepted for a tick already closed, not published
        self.waited_for_controller = 0  # held ticks that waited for an answering controller
        self.waits_in_vain = 0  # of those, ticks the controller did not answer in time (closed as held)
        self.pending_dropped = 0  # setpoints of the next tick beyond PENDING_MAX, dropped unjudged
        self.old_states = 0  # states not newer than the tick being served, ignored
        self._pending: list[tuple[str, np.ndarray, int]] = []  # (name, pressures, stamp_ns) of the next tick
        self._good_heard_s: dict[str, float] = {}  # own time of each controller's last good setpoint
        self._active_answered = False  # the active sent a finite, not future setpoint since the last state
        self._active_heard_s: float | None = None  # own time of the active's last such setpoint
        self._waited_ns: int | None = None  # the tick last waited for
        self._may_wait = True  # False from a wait in vain until a command is accepted (or a switch)

    def now_s(self) -> float:
        """The tick being served [s] (0 before the first state)."""
        return self.clock_s

    @property
    def pending(self) -> int:
        """Setpoints of the next tick waiting for its state."""
        return len(self._pending)

    def setpoint(self, name: str, pressures: np.ndarray, stamp_ns: int) -> list[Event]:
        """A setpoint of controller `name` (a known one: the node drops the others), one value per chamber."""
        now = self.clock_s
        stamp_s = stamp_ns / NS_PER_S
        if name == self.selector.active:
            # an answer to this or an older tick (too old is fine: it is catching up); NaN or ahead is not
            finite = all(math.isfinite(v) for v in pressures)
            if finite and self.regulator.out_of_window(stamp_s, now) != "future":
                self._active_answered = True
                self._active_heard_s = now
        if stamp_s > now + SAME_TIME_S and self.regulator.admit(stamp_s, now) is None:
            if len(self._pending) < PENDING_MAX:  # the next tick's, ahead of its state: judged on that tick
                self._pending.append((name, pressures, stamp_ns))
            else:
                self.pending_dropped += 1
            return []
        return self._judge_now(name, pressures, stamp_ns)

    def state(self, stamp_ns: int) -> list[Event]:
        """A state of the plant (the clock source) stamped `stamp_ns`: close a missed tick as held, advance
        the clock, apply due switches, judge the pending setpoints of this tick, then the watchdog."""
        if not isinstance(stamp_ns, int):
            raise ValueError(f"lockstep: a state's stamp must be integer ns, got {stamp_ns!r}")
        if self.tick_ns is not None and stamp_ns <= self.tick_ns:
            self.old_states += 1
            return []
        events: list[Event] = []
        if self.tick_ns is not None and self.served_ns < self.tick_ns:
            events.append(self._close_missed(self.tick_ns))
        self.tick_ns = stamp_ns
        self.clock_s = max(self.clock_s, stamp_ns / NS_PER_S)
        events += self._switches(self.clock_s)
        events += self._judge_pending()
        events += self._watch(stamp_ns)
        return events

    def stop(self, via: str) -> Applied:
        """Emergency stop at the tick served, latched: the safe pressure to publish. If this tick's pressure
        is already out (the plant applies the first of a tick), stamped the next tick."""
        now = self.clock_s
        stamp_ns = round(now * NS_PER_S)
        if stamp_ns <= self.served_ns:
            stamp_ns = max(self.served_ns, stamp_ns + round(self.period_s * NS_PER_S))
        return self._stop(stamp_ns, now, via)

    def reset(self) -> str | None:
        """Clear a latched stop (what was latched, or None). The watchdog's age restarts at the tick served
        if the active controller was heard in the last period, so the next tick waits for its command; a
        dead one's does not (that tick waited the plant's lockstep timeout for nothing, at every reset)."""
        heard = self._active_heard_s
        live = heard is not None and self.clock_s - heard <= self.period_s + 1e-9
        return self.regulator.reset(self.clock_s if live else None)

    def _judge_now(self, name: str, pressures: np.ndarray, stamp_ns: int) -> list[Event]:
        """`_judge` at the tick served, with the lockstep's closed ticks and held closes."""
        now = self.clock_s
        stamp_s = stamp_ns / NS_PER_S
        if np.all(np.isfinite(pressures)) and self.regulator.out_of_window(stamp_s, now) is None:
            self._good_heard_s[name] = now  # what a hand-over may count as heard
        closed = stamp_ns <= self.served_ns
        event = self._judge(name, pressures, stamp_ns, now, closed)
        if event is None:
            return []
        if isinstance(event, Late):
            self.late += 1
        if (
            isinstance(event, Refused)
            and event.decision in REFUSED_CLOSE_TICK
            and abs(stamp_s - now) < SAME_TIME_S
            and not closed
        ):
            return [event, self._hold(stamp_ns)]  # this tick's command is bad or refused: the held (safe) pressure
        return [event]

    def _close_missed(self, tick_ns: int) -> Applied:
        """The tick served had no applied pressure (the active missed it): closed with the pressure held."""
        if self._waited_ns == tick_ns:  # waited for the controller there, in vain
            self.waits_in_vain += 1
            self._may_wait = False
        return self._hold(tick_ns)

    def _judge_pending(self) -> list[Event]:
        events: list[Event] = []
        pending, self._pending = self._pending, []
        for name, pressures, stamp_ns in pending:
            if stamp_ns / NS_PER_S > self.clock_s + SAME_TIME_S:
                self._pending.append((name, pressures, stamp_ns))
            else:
                events += self._judge_now(name, pressures, stamp_ns)
        return events

    def _watch(self, stamp_ns: int) -> list[Event]:
        """The watchdog at the tick `stamp_ns`: the hold pressure at once, or a wait for the active."""
        holding = self.regulator.stale or self.regulator.latched is not None  # the plant has the hold pressure
        answering, self._active_answered = self._active_answered, False
        if not self.regulator.check_stale(self.clock_s):
            return []
        if holding and answering and self._may_wait:
            # the plant holds the hold pressure it already has, so waiting changes no pressure; a tick the
            # controller misses is closed as held on the next state, as any tick
            self.waited_for_controller += 1
            self._waited_ns = stamp_ns
            return []
        return [self._hold(stamp_ns)]  # the trip itself, or a controller silent since the last state

    def _switched(self, t_s: float) -> None:
        active = self.selector.active
        heard = self._good_heard_s.get(active)
        if heard is not None and active == self.selector.fallback:
            self.regulator.hand_over(heard, t_s)  # the watchdog now watches the fallback
        self._may_wait = True  # a new active controller: it gets its wait

    def _accepted(self) -> None:
        self._may_wait = True  # the active drives (or catches up) again: worth waiting for


def wall_clock_s() -> float:
    """The wall time now [s], realtime's own clock."""
    return time.time_ns() / NS_PER_S


class Realtime(_Protocol):
    """The wall time is the clock: setpoints judged on arrival, the watchdog on the node's timer."""

    def __init__(
        self, regulator: PressureRegulator, selector: Selector, wall_s: Callable[[], float] = wall_clock_s
    ) -> None:
        super().__init__(regulator, selector)
        self.wall_s = wall_s

    def now_s(self) -> float:
        """The wall time now [s]."""
        return self.wall_s()

    def setpoint(self, name: str, pressures: np.ndarray, stamp_ns: int, now_s: float | None = None) -> list[Event]:
        """A setpoint of controller `name`, judged at its arrival `now_s` (default: the wall time now)."""
        event = self._judge(name, pressures, stamp_ns, self.now_s() if now_s is None else now_s, closed=False)
        return [] if event is None else [event]

    def watch(self) -> list[Event]:
        """The node's timer: due switches, then the watchdog (a trip: the hold pressure, stamped now)."""
        now = self.now_s()
        events = self._switches(now)
        if self.regulator.check_stale(now):
            events.append(self._hold(round(now * NS_PER_S)))
        return events

    def stop(self, via: str) -> Applied:
        """Emergency stop now, latched: the safe pressure to publish, stamped with the wall time."""
        now = self.now_s()
        return self._stop(round(now * NS_PER_S), now, via)

    def reset(self) -> str | None:
        """Clear a latched stop (what was latched, or None). The watchdog's age is not restarted: its first
        check trips and the hold is published every check, so the applied stream has no gap."""
        return self.regulator.reset(None)


def protocol(lockstep: bool, regulator: PressureRegulator, selector: Selector, period_s: float) -> Lockstep | Realtime:
    """The protocol of a timing mode: the plant's ticks in lockstep, the wall clock in realtime."""
    return Lockstep(regulator, selector, period_s) if lockstep else Realtime(regulator, selector)
