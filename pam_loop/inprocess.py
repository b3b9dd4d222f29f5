"""The whole loop in one process, no DDS: the realtime loop's tick (`pam_loop.cycle`), back to back.

Per tick k (`LoopCycle.step`): plant measures -> reference(t_k) -> selector -> every controller's law
(a law that did not steer the last tick reset to the applied pressure first: the standby ones) ->
regulator (watchdog, limits) -> the plant's clamp -> plant advances one period (not after the last
tick). A realtime loop run and a lockstep graph run give the same numbers as this loop (but where
the regulator refuses a command: the graph's controller nodes then reset their law, this loop and the
realtime one do not, see `pam_loop.cycle`). A law that raises ends the run with its error (the
realtime loop stops that controller instead).

On the numba path a run of one controller whose model, law and sensors have compiled forms runs
as one compiled call (`pam_loop.fastloop`: the same steps, the same bits, 6-15x faster per CPU s);
every other run, and every run on the pure-Python path, takes the Python loop (the reference).
`RunResult.loop` says which ran.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_control.compiled import kernel_override, kernel_path
from pam_control.laws import build_law
from pam_control.reference import load_scenario
from pam_control.regulator import PressureRegulator
from pam_interfaces.config import ConfigError
from pam_interfaces.messages import NS_PER_S
from pam_interfaces.rig import rig_section
from pam_interfaces.signals import Measurement
from pam_loop import fastloop
from pam_loop.cycle import TickRecord, make_cycle, run_ticks
from pam_sim.plant import Plant


@dataclass
class RunResult:
    """Time series of one run, one row per control tick."""

    t_s: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    reference: np.ndarray
    setpoint_pa: np.ndarray
    applied_pa: np.ndarray
    pressure_pa: np.ndarray
    reports: dict[str, dict[str, str]]  # law.report() of each controller that has one
    regulator: dict[str, int] = field(default_factory=dict)  # the regulator's counters at the end
    loop: str = "python"  # which loop ran: `python` (`pam_loop.cycle`'s tick) or `compiled` (`pam_loop.fastloop`)


Tick = TickRecord  # what one tick published, for a caller that records it (`on_tick`)


def run_inprocess(
    parameters: Mapping[str, Any],
    controller: str,
    scenario: str,
    duration_s: float,
    standby: tuple[str, ...] = (),
    schedule: tuple[str, ...] = (),
    on_tick: Callable[[Tick], None] | None = None,
    kernel: str | None = None,
    loop: str = "auto",
) -> RunResult:
    """Run `controller` on the rig for `duration_s` s of `scenario`; ticks 0..K inclusive.

    `standby` controllers run alongside; `schedule` holds switch requests `name@t`;
    `on_tick` (optional) sees every tick's signals (a campaign records its worst runs so);
    `kernel`: `python` or `numba` for the plant model and laws (None: PAM_KERNEL, see
    `pam_control.compiled`; a graph run reads the same variable). On the numba path a run of one
    controller takes the compiled loop where it has one (`pam_loop.fastloop`, the same bits);
    `loop="python"` runs the Python loop always (the reference; bench/sim_speed.py's A/B).
    """
    if loop not in ("auto", "python"):
        raise ValueError(f"loop must be 'auto' or 'python', got {loop!r}")
    one_controller = not standby and not schedule and on_tick is None
    if loop == "auto" and one_controller and _numba_path(kernel) and fastloop.may_compile(parameters, controller):
        result = _run_compiled(parameters, controller, scenario, duration_s, kernel)
        if result is not None:
            return result
    return _run_python(parameters, controller, scenario, duration_s, standby, schedule, on_tick, kernel)


def _numba_path(kernel: str | None) -> bool:
    """True if models and laws built now take the numba path (a bad name: False, the Python loop refuses it)."""
    try:
        return kernel_path(kernel) == "numba"
    except ConfigError:
        return False


def _run_compiled(
    parameters: Mapping[str, Any], controller: str, scenario: str, duration_s: float, kernel: str | None
) -> RunResult | None:
    """The run by the compiled loop; built as `_run_python` builds it (so a bad rig fails alike). None: this
    run has no compiled form after all (or raised in it), the Python loop runs it from scratch."""
    rig = rig_section(parameters)
    period = rig.timing.period_s
    with kernel_override(kernel):
        plant = Plant(parameters["plant"], period, rig.timing.integration_step_s)
        plant.check_chambers(rig.chambers)
        law = build_law(rig, parameters, controller)
        regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), period)
    reference = load_scenario(parameters, scenario, len(rig.outputs))
    ticks = round(duration_s / period) + 1
    arrays = fastloop.run_compiled(plant, law, reference, regulator, ticks, round(period * NS_PER_S))
    if arrays is None:
        return None
    reports = {controller: law.report()} if hasattr(law, "report") else {}
    return RunResult(
        arrays["t_s"],
        arrays["position"],
        arrays["velocity"],
        arrays["reference"],
        arrays["setpoint"],
        arrays["applied"],
        arrays["pressure"],
        reports,
        regulator=dict(vars(regulator.counters)),
        loop="compiled",
    )


def _run_python(
    parameters: Mapping[str, Any],
    controller: str,
    scenario: str,
    duration_s: float,
    standby: tuple[str, ...],
    schedule: tuple[str, ...],
    on_tick: Callable[[Tick], None] | None,
    kernel: str | None,
) -> RunResult:
    """The Python loop: the realtime loop's tick (`pam_loop.cycle`) back to back; every run can take it,
    the reference of the compiled one."""
    rig = rig_section(parameters)
    period = rig.timing.period_s
    names = (controller, *standby)
    with kernel_override(kernel):
        plant = Plant(parameters["plant"], period, rig.timing.integration_step_s)
        plant.check_chambers(rig.chambers)
        laws = {name: build_law(rig, parameters, name) for name in names}
        reference = load_scenario(parameters, scenario, len(rig.outputs))
        ticks = round(duration_s / period) + 1
        cycle = make_cycle(rig, _RunPlant(plant, ticks), reference, names, schedule=schedule, raise_law_errors=True)
    for slot in cycle.slots:
        slot.activate(laws[slot.name])
    rows = _Rows()
    if on_tick is None:
        run_ticks(cycle, ticks, round(period * NS_PER_S), rows.add)
    else:

        def record(tick: Tick) -> None:
            rows.add(tick)
            on_tick(tick)

        run_ticks(cycle, ticks, round(period * NS_PER_S), record)
    reports = {name: law.report() for name, law in laws.items() if hasattr(law, "report")}
    return rows.result(reports, dict(vars(cycle.regulator.counters)))


class _RunPlant:
    """The simulated plant as the loop's source for ticks 0..K: the write of the last tick is not
    simulated (the run ends there; a plant that would blow up after it does not fail the run)."""

    def __init__(self, plant: Plant, ticks: int) -> None:
        self.measure: Callable[[], Measurement] = plant.measure
        self.advance = plant.advance
        self.advances_left = ticks - 1

    def apply(self, pressures_pa: np.ndarray) -> None:
        if self.advances_left > 0:
            self.advances_left -= 1
            self.advance(pressures_pa)

    def safe(self) -> None:
        """Nothing to write: the simulation stops with the run."""


class _Rows:
    """RunResult's time series, one row per tick, gathered from the tick records (`add`, every tick)."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.columns: dict[str, list[np.ndarray]] = {name: [] for name in _COLUMNS}
        self.add = self._adder()

    def _adder(self) -> Callable[[Tick], None]:
        """The per-tick `add`, a closure over the lists' bound appends (500-1000 calls per simulated s)."""
        add_time = self.times.append
        add_position, add_velocity, add_reference, add_setpoint, add_applied, add_pressure = (
            self.columns[name].append for name in _COLUMNS
        )

        def add(tick: Tick) -> None:
            m = tick.measurement
            add_time(tick.t_s)
            add_position(m.position)
            add_velocity(m.velocity)
            add_reference(tick.reference.position)
            add_setpoint(tick.setpoints[tick.active])
            add_applied(tick.applied_pa)
            add_pressure(m.pressure_pa)

        return add

    def result(self, reports: dict[str, dict[str, str]], regulator: dict[str, int]) -> RunResult:
        # rows all of one length: concatenated then shaped (np.array of the list of rows gives the same
        # array, 2x slower: ~1 us per 1 kHz tick)
        series = {name: np.concatenate(rows).reshape(len(rows), -1) for name, rows in self.columns.items()}
        return RunResult(
            np.array(self.times),
            series["position"],
            series["velocity"],
            series["reference"],
            series["setpoint"],
            series["applied"],
            series["pressure"],
            reports,
            regulator=regulator,
        )


_COLUMNS = ("position", "velocity", "reference", "setpoint", "applied", "pressure")
