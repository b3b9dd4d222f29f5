"""One period of a rig's control loop by direct calls: read -> reference -> laws -> regulator -> write.

This is the critical path of a realtime period, the way ros2_control's controller manager runs
read -> update -> write for its active controllers: one thread, no middleware in between, so the
period holds whatever the DDS round trip costs on the machine. No rclpy here: the nodes of the loop
process (`pam_loop.nodes`) only configure what runs (controller slots), feed operator commands in
(`LoopCycle.command`) and publish each `TickRecord` off the loop thread. The in-process simulation
(`pam_loop.inprocess`) runs this same tick back to back (`run_ticks`); the compiled loop
(`pam_loop.fastloop`) is its one-controller form, step for step.

Order per tick (`LoopCycle.step`): read (the plant measures) -> operator commands (stops first) ->
reference(t) -> the selector's due switches -> every configured, active controller's law (reset
first unless it steered the last tick: bumpless) -> the regulator's watchdog, then the active
controller's setpoint through the regulator's limits -> the plant clamps once more -> write. Time
`t` is run time [s]: the tick count times the period, the clock of the laws, the reference, the
selector and the regulator's watchdog: a tick that runs late is still one period after the one
before, so one late period is not a stale command (the watchdog trips only when no setpoint was
accepted for `stale_periods` ticks: a controller that stops).

A law is reset to the measured state and the applied pressure when it did not steer the last
tick: at its activation, while another controller (or none) drove, and while an emergency stop
held the rig (so it resumes from the safe pressure, without the windup of the stop). A law whose
own command the regulator refused (non-finite, or after the watchdog it tripped) still steered:
its state is what produced the command, and it is not reset into driving again.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from pam_control.laws import ControlLaw
from pam_control.reference import ReferenceGenerator
from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_interfaces.messages import NS_PER_S
from pam_interfaces.rig import Limits, RigConfig
from pam_interfaces.signals import Measurement, Reference

COMPUTE_SAMPLES_MAX = 10_000  # per slot between two diagnostics reports (bounded memory)
ERROR_CHARS = 200
COMMANDS_PER_TICK = 8
LOOP_REPORT = "loop_report.json"  # in a run directory: the loop's own count of who drove (pam-run's verdict)
COMMANDS_QUEUED_MAX = 256


class LoopSource(Protocol):
    """Where measurements come from and commands go (the simulated plant or a DAQ)."""

    def measure(self) -> Measurement: ...

    def apply(self, pressures_pa: np.ndarray) -> None: ...

    def safe(self) -> None: ...


@dataclass
class ControllerSlot:
    """One controller of the loop: its law (None until configured) and whether it may run.

    Written by the controller node's lifecycle transitions (another thread), read by the loop once per
    tick: a law replaced while a tick runs is used to the end of that tick."""

    name: str
    law: ControlLaw | None = None
    active: bool = False
    needs_reset: bool = True
    error: str = ""  # the law raised: it stays out until it is activated again
    last_good_s: float | None = None  # run time of its last finite setpoint (the fallback's: a hand-over reads it)
    ticks: int = 0
    compute_s: list[float] = field(default_factory=list)

    generation: int = 0  # bumped by each activation: a fault of the law before is not the new one's

    def activate(self, law: ControlLaw) -> None:
        """Run `law` from the next tick on, bumplessly (out of the loop while its fields change)."""
        self.active = False
        self.generation += 1
        self.law, self.error, self.needs_reset = law, "", True
        self.active = True

    def deactivate(self) -> None:
        """No more ticks for this controller (its lifecycle left active)."""
        self.active = False


class TickRecord(NamedTuple):
    """What one tick read, computed and wrote: everything its topics publish (a tuple: made every tick)."""

    k: int
    stamp_ns: int  # the sample's wall time (CLOCK_REALTIME), the stamp of every message of the tick
    t_s: float  # run time of the tick
    measurement: Measurement
    reference: Reference
    setpoints: dict[str, np.ndarray]  # of each controller that computed this tick
    applied_pa: np.ndarray
    source: str  # who drove the applied pressure: a controller, `watchdog`, `held` or `emergency_stop`
    active: str  # the selector's active controller
    latency_ns: int  # from the sample to the command handed to the output

    @property
    def t_ns(self) -> int:
        """Run time in ns (k x period): the stamp of an in-process run's messages."""
        return round(self.t_s * NS_PER_S)


# TickRecord's fields in order, unchecked (what its `_make` does): half the cost of a call, every tick
_new_record = tuple.__new__
_clock, _clock_ns = time.perf_counter, time.perf_counter_ns  # module globals: read once per tick
_NO_STOPS: list[threading.Event] = []  # no emergency stop queued (never appended to)

Command = Callable[["LoopCycle", float], None]  # an operator action, applied at the start of a tick


class LoopCycle:
    """The rig's parts wired by direct calls; `step` runs one tick.

    `raise_law_errors`: False (the realtime loop) stops a controller whose law raises and goes on
    without it; True (the in-process simulation) lets the error end the run, so a campaign's row
    names it and the compiled loop's re-run raises the same words."""

    def __init__(
        self,
        source: LoopSource,
        reference: ReferenceGenerator,
        regulator: PressureRegulator,
        selector: Selector,
        slots: Sequence[ControllerSlot],
        limits: Limits,
        *,
        raise_law_errors: bool = False,
    ) -> None:
        self.source = source
        self.reference = reference
        self.regulator = regulator
        self.selector = selector
        self.slots = list(slots)
        self.limits = limits
        self.raise_law_errors = raise_law_errors
        self.commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self.driver = ""  # who drove the last tick
        self.steered = ""  # whose command the regulator judged on the last tick (module docstring: resets)
        self.switched = False  # the active controller changed on the last tick
        self.plant_clamped = 0  # applied pressures the plant clamped (the regulator let them out of range)
        self.law_errors = 0
        self.commands_dropped = 0  # operator commands refused: the queue was full
        self._stops: queue.SimpleQueue[tuple[str, threading.Event]] = queue.SimpleQueue()

    def command(self, action: Command) -> bool:
        """Queue an operator action (any thread); the loop applies it at the start of its next tick. False
        (and counted) when COMMANDS_QUEUED_MAX wait already: a stray's flood is bounded in memory too."""
        if self.commands.qsize() >= COMMANDS_QUEUED_MAX:
            self.commands_dropped += 1
            return False
        self.commands.put(action)
        return True

    def request_stop(self, reason: str) -> threading.Event:
        """An emergency stop from any thread, never refused or queued behind other commands: applied at
        the start of the next tick; the event is set once that tick has written the safe pressure."""
        written = threading.Event()
        self._stops.put((reason, written))
        return written

    def step(self, k: int, stamp_ns: int, t_s: float) -> TickRecord:
        """Tick `k` in the module docstring's order: read, operator commands, reference, selector, laws,
        regulator, the plant's clamp, write. A source fault (RuntimeError) propagates, outputs safe."""
        sampled = _clock_ns()
        source, selector = self.source, self.selector
        measurement = source.measure()
        stops = _NO_STOPS if self._stops.empty() and self.commands.empty() else self._take_commands(t_s)
        reference = self.reference(t_s)
        self.switched = selector.tick(t_s)  # the selector's due switches
        if self.switched:
            self._hand_over(t_s)
        setpoints = self._run_laws(k, t_s, measurement, reference)
        applied, driver = self._regulate(t_s, setpoints)
        output = self._plant_clamp(applied)
        latency = _clock_ns() - sampled
        try:  # write
            source.apply(output)
        except RuntimeError:
            source.safe()
            raise
        finally:
            for written in stops:
                written.set()
        self.driver = driver
        return _new_record(
            TickRecord, (k, stamp_ns, t_s, measurement, reference, setpoints, output, driver, selector.active, latency)
        )

    def _take_commands(self, t_s: float) -> list[threading.Event]:
        """The queued emergency stops (every one, first), then at most COMMANDS_PER_TICK other commands (a
        stray's flood waits its turn, ticks stay short); the stops' events, set once the tick is written."""
        stops = []
        while not self._stops.empty():
            reason, written = self._stops.get_nowait()
            self.regulator.emergency_stop(t_s, reason)
            stops.append(written)
        for _ in range(COMMANDS_PER_TICK):
            if self.commands.empty():
                break
            self.commands.get_nowait()(self, t_s)
        return stops

    def _run_laws(self, k: int, t_s: float, measurement: Measurement, reference: Reference) -> dict[str, np.ndarray]:
        """Every configured, active controller's setpoint; a law that did not steer the last tick is reset
        first (bumpless, module docstring)."""
        setpoints: dict[str, np.ndarray] = {}
        fallback, steered, clock = self.selector.fallback, self.steered, _clock
        for slot in self.slots:
            law, generation, name = slot.law, slot.generation, slot.name
            if law is None or not slot.active or slot.error:
                continue
            started = clock()
            try:
                if k == 0 or slot.needs_reset or steered != name:
                    law.reset(measurement, self.regulator.applied)
                    slot.needs_reset = False
                setpoint = law.compute(t_s, measurement, reference)
            except Exception as err:  # a law's fault stops that controller, never the realtime loop
                if self.raise_law_errors:
                    raise
                if slot.generation == generation:  # not a law activated meanwhile
                    slot.error = f"{type(err).__name__}: {err}"[:ERROR_CHARS]
                self.law_errors += 1
                continue
            setpoints[name] = setpoint
            if name == fallback and _all_finite(setpoint):
                slot.last_good_s = t_s
            samples = slot.compute_s
            if len(samples) < COMPUTE_SAMPLES_MAX:
                samples.append(clock() - started)
            slot.ticks += 1
        return setpoints

    def _hand_over(self, t_s: float) -> None:
        """The fallback took over: the watchdog watches it from its own last good setpoint (a tick ago), so
        its first command is not preceded by a safe-pressure tick (`PressureRegulator.hand_over`)."""
        selector = self.selector
        if selector.active != selector.fallback:
            return
        slot = next((s for s in self.slots if s.name == selector.active), None)
        if slot is not None and slot.last_good_s is not None:
            self.regulator.hand_over(slot.last_good_s, t_s)

    def _regulate(self, t_s: float, setpoints: dict[str, np.ndarray]) -> tuple[np.ndarray, str]:
        """The watchdog, then the active controller's setpoint through the limits: (applied, who drove)."""
        regulator, accepts = self.regulator, self.selector.accepts
        driver = self.hold_label() if regulator.check_stale(t_s) else "held"
        applied, steered = None, ""
        for name, setpoint in setpoints.items():
            if accepts(name, t_s):
                applied = regulator.apply(setpoint, t_s, t_s)
                driver = name if regulator.accepted else self.hold_label()
                steered = "" if driver == "emergency_stop" else name
        self.steered = steered
        return (regulator.applied if applied is None else applied), driver

    def hold_label(self) -> str:
        """Who holds the output when no controller's command was let through."""
        latched = self.regulator.latched
        if latched is not None:
            return "watchdog" if latched.startswith("stale") else "emergency_stop"
        return "watchdog" if self.regulator.stale else "held"

    def _plant_clamp(self, applied: np.ndarray) -> np.ndarray:
        """The plant's own limit, once more before anything moves (never NaN: safe pressure instead)."""
        low, high = self.limits.pressure_min_pa, self.limits.pressure_max_pa
        values = applied.tolist()
        for value in values:
            if not low <= value <= high:  # NaN too
                break
        else:
            return applied
        self.plant_clamped += 1
        if not all(map(math.isfinite, values)):
            return np.full(len(values), self.limits.safe_pressure_pa)
        return np.array([min(max(v, low), high) for v in values])

    def emergency_stop(self, t_s: float, reason: str) -> None:
        """Safe pressure from this tick on, latched until `reset` (an operator command)."""
        self.regulator.emergency_stop(t_s, reason)


def _all_finite(setpoint: np.ndarray) -> bool:
    """Every element finite (on Python floats: numpy's isfinite costs more than the whole check here)."""
    values = setpoint.tolist() if type(setpoint) is np.ndarray and setpoint.ndim == 1 else np.ravel(setpoint).tolist()
    return all(map(math.isfinite, values))


def make_selector(
    rig: RigConfig, controllers: Sequence[str], fallback: str = "", schedule: Sequence[str] = ()
) -> Selector:
    """The selector of a run: `controllers[0]` active, the others known; `schedule` holds `name@t` requests."""
    selector = Selector(
        active=controllers[0],
        fallback=fallback,
        stale_after_s=rig.watchdog.stale_periods * rig.timing.period_s,
        known=frozenset(controllers),
    )
    for request in schedule:
        selector.request(request, 0.0)
    return selector


def make_cycle(
    rig: RigConfig,
    source: LoopSource,
    reference: ReferenceGenerator,
    controllers: Sequence[str],
    fallback: str = "",
    schedule: Sequence[str] = (),
    *,
    raise_law_errors: bool = False,
) -> LoopCycle:
    """The loop of a rig with one empty slot per controller (a slot runs once given a law: `activate`);
    `raise_law_errors`: see `LoopCycle`."""
    regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), rig.timing.period_s)
    slots = [ControllerSlot(name) for name in controllers]
    selector = make_selector(rig, controllers, fallback, schedule)
    return LoopCycle(source, reference, regulator, selector, slots, rig.limits, raise_law_errors=raise_law_errors)


def run_ticks(cycle: LoopCycle, ticks: int, period_ns: int, on_tick: Callable[[TickRecord], None] | None = None) -> int:
    """Ticks 0 .. ticks-1 back to back on run time k x period (no wall clock), stamped with it: the loop as
    a fast in-process simulation, the same numbers as a realtime run of the same rig. Returns the ticks run."""
    step = cycle.step
    for k in range(ticks):
        t_ns = k * period_ns
        record = step(k, t_ns, t_ns / NS_PER_S)
        if on_tick is not None:
            on_tick(record)
    return ticks
