"""The whole loop in one process, no DDS: the same objects and the same order as the graph.

Per tick k: plant measures -> reference(t_k) -> every controller's law (the standby ones
reset to the last applied pressure first) -> selector -> regulator (watchdog, limits) ->
plant advances one period. A lockstep graph run gives the same numbers as this loop.

On the numba path a run of one controller whose model, law and sensors have compiled forms runs
as one compiled call (`pam_loop.fastloop`: the same operations, the same bits, 6-15x faster per CPU s);
every other run, and every run on the pure-Python path, takes the Python loop here (the
reference). `RunResult.loop` says which ran.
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
from pam_control.selector import Selector
from pam_interfaces.config import ConfigError
from pam_interfaces.messages import NS_PER_S
from pam_interfaces.rig import rig_section
from pam_interfaces.signals import Measurement, Reference
from pam_loop import fastloop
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
    loop: str = "python"  # which loop ran: `python` (this module's) or `compiled` (`pam_loop.fastloop`)


@dataclass
class Tick:
    """What one tick published, for a caller that records it (`on_tick`)."""

    k: int
    t_ns: int
    measurement: Measurement
    reference: Reference
    setpoints: dict[str, np.ndarray]
    applied_pa: np.ndarray
    source: str  # who the applied pressure came from (a controller, or `watchdog`)
    active: str  # the selector's active controller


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
    reference = load_scenario(parameters, scenario, len(rig.outputs))
    regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), period)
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
    """The Python loop: every run can take it; the reference of the compiled one."""
    rig = rig_section(parameters)
    period = rig.timing.period_s
    names = (controller, *standby)
    with kernel_override(kernel):
        plant = Plant(parameters["plant"], period, rig.timing.integration_step_s)
        plant.check_chambers(rig.chambers)
        laws = {name: build_law(rig, parameters, name) for name in names}
    reference = load_scenario(parameters, scenario, len(rig.outputs))
    regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), period)
    selector = Selector(active=controller, stale_after_s=rig.watchdog.stale_periods * period, known=frozenset(standby))
    for request in schedule:
        selector.request(request, 0.0)
    source = ""
    applied = regulator.applied
    ticks = round(duration_s / period) + 1
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("position", "velocity", "reference", "setpoint", "applied", "pressure")
    }
    times: list[float] = []
    # bound once, called every tick (the loop runs 500-1000 ticks per simulated second)
    add_time, add_position, add_velocity, add_reference, add_setpoint, add_applied, add_pressure = (
        times.append,
        *(rows[k].append for k in ("position", "velocity", "reference", "setpoint", "applied", "pressure")),
    )
    measure, advance, check_stale, apply = plant.measure, plant.advance, regulator.check_stale, regulator.apply
    select, accepts = selector.tick, selector.accepts
    law_items = list(laws.items())
    period_ns = round(period * NS_PER_S)
    last = ticks - 1
    for k in range(ticks):
        t = k * period_ns / NS_PER_S  # exactly as the graph's stamps convert
        measurement = measure()
        ref = reference(t)
        select(t)
        setpoints = {}
        for name, law in law_items:
            if k == 0 or source != name:
                law.reset(measurement, regulator.applied)
            setpoints[name] = law.compute(t, measurement, ref)
        if check_stale(t):
            source = "watchdog"
        for name, candidate in setpoints.items():
            if accepts(name, t):
                applied = apply(candidate, t)
                source = name
        add_time(t)
        add_position(measurement.position)
        add_velocity(measurement.velocity)
        add_reference(ref.position)
        add_setpoint(setpoints[selector.active])
        add_applied(applied)
        add_pressure(measurement.pressure_pa)
        if on_tick is not None:
            on_tick(Tick(k, k * period_ns, measurement, ref, setpoints, applied, source, selector.active))
        if k < last:
            advance(applied)
    reports = {name: law.report() for name, law in laws.items() if hasattr(law, "report")}
    # one row per tick, all of one length: concatenated then shaped (np.array of the list of rows gives
    # the same array, 2x slower: ~1 us per 1 kHz tick)
    series = {k: np.concatenate(v).reshape(len(v), -1) for k, v in rows.items()}
    return RunResult(
        np.array(times),
        series["position"],
        series["velocity"],
        series["reference"],
        series["setpoint"],
        series["applied"],
        series["pressure"],
        reports,
        regulator=dict(vars(regulator.counters)),
    )
