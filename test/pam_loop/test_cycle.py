"""The loop's tick by direct calls: the same numbers as the in-process reference loop, and what
operator commands, a failing law and a deactivated controller do to who drives."""

from __future__ import annotations

import numpy as np
import pytest

from pam_control.laws import build_law
from pam_control.reference import load_scenario
from pam_interfaces.rig import rig_section
from pam_loop.cycle import TickRecord, make_cycle, run_ticks
from pam_loop.inprocess import run_inprocess
from pam_sim.plant_node import SimulatedSource


def cycle_of(params: dict, controllers: tuple[str, ...] = ("pid",), **kwargs):
    rig = rig_section(params)
    source = SimulatedSource(params, rig)
    cycle = make_cycle(rig, source, load_scenario(params, "steps", len(rig.outputs)), controllers, **kwargs)
    for slot in cycle.slots:
        slot.activate(build_law(rig, params, slot.name))
    return rig, cycle


def test_the_loop_runs_the_numbers_of_the_in_process_loop(single_pam_params: dict) -> None:
    rig, cycle = cycle_of(single_pam_params)
    records: list[TickRecord] = []
    run_ticks(cycle, 301, round(rig.timing.period_s * 1e9), records.append)
    reference = run_inprocess(single_pam_params, "pid", "steps", 3.0, loop="python")
    assert len(records) == len(reference.t_s) == 301
    assert np.array_equal(np.array([r.measurement.position for r in records]), reference.position)
    assert np.array_equal(np.array([r.applied_pa for r in records]), reference.applied_pa)
    assert {r.source for r in records} == {"pid"}


def test_a_law_that_raises_stops_its_controller_and_the_watchdog_takes_the_ticks(single_pam_params: dict) -> None:
    rig, cycle = cycle_of(single_pam_params)
    slot = cycle.slots[0]
    law = slot.law
    calls = [0]

    class Failing:
        def reset(self, *args):
            law.reset(*args)

        def compute(self, *args):
            calls[0] += 1
            if calls[0] > 50:
                raise ZeroDivisionError("law broke")
            return law.compute(*args)

    slot.activate(Failing())
    records: list[TickRecord] = []
    run_ticks(cycle, 60, round(rig.timing.period_s * 1e9), records.append)
    sources = [r.source for r in records]
    assert sources[:50] == ["pid"] * 50
    assert sources[50] == "held"  # within the stale limit the last command is held
    assert set(sources[51:]) == {"watchdog"}
    assert np.allclose(records[-1].applied_pa, rig.limits.safe_pressure_pa)
    assert slot.error.startswith("ZeroDivisionError: law broke") and cycle.law_errors == 1


def test_in_process_a_law_that_raises_ends_the_run_with_its_error(single_pam_params: dict) -> None:
    """`raise_law_errors` (the in-process loop): the law's own error, where the realtime loop goes on."""
    _, cycle = cycle_of(single_pam_params, raise_law_errors=True)

    class Failing:
        def reset(self, *args):
            pass

        def compute(self, *args):
            raise ZeroDivisionError("law broke")

    cycle.slots[0].activate(Failing())
    with pytest.raises(ZeroDivisionError, match="law broke"):
        cycle.step(0, 0, 0.0)
    assert cycle.law_errors == 0 and not cycle.slots[0].error


def test_a_law_is_reset_unless_it_steered_the_last_tick(single_pam_params: dict) -> None:
    """Reset at tick 0 and while an emergency stop holds the rig (it resumes from the safe pressure);
    not while the regulator refuses its own non-finite command (its state produced it)."""
    rig, cycle = cycle_of(single_pam_params)
    law, tick, resets = cycle.slots[0].law, [0], []

    class Counted:
        def reset(self, measurement, applied):
            resets.append(tick[0])
            law.reset(measurement, applied)

        def compute(self, t_s, measurement, reference):
            setpoint = law.compute(t_s, measurement, reference)
            return setpoint * np.nan if 20 <= tick[0] < 25 else setpoint

    cycle.slots[0].activate(Counted())
    period_ns = round(rig.timing.period_s * 1e9)
    sources = []
    for k in range(50):
        tick[0] = k
        if k == 40:
            cycle.command(lambda c, t: c.emergency_stop(t, "test stop"))
        if k == 45:
            cycle.command(lambda c, t: c.regulator.reset(t))
        sources.append(cycle.step(k, k * period_ns, k * period_ns / 1e9).source)
    assert sources[20:25] == ["held", "watchdog", "watchdog", "watchdog", "watchdog"]  # stale after 1 period
    assert sources[25] == "pid" and set(sources[40:45]) == {"emergency_stop"} and set(sources[45:]) == {"pid"}
    assert resets == [0, 41, 42, 43, 44, 45]


def test_a_deactivated_controller_gives_its_ticks_to_the_fallback_bumplessly(single_pam_params: dict) -> None:
    rig, cycle = cycle_of(single_pam_params, ("pid", "pid_fallback"), fallback="pid_fallback")
    records: list[TickRecord] = []
    period_ns = round(rig.timing.period_s * 1e9)
    run_ticks(cycle, 100, period_ns, records.append)
    cycle.slots[0].deactivate()
    for k in range(100, 110):
        records.append(cycle.step(k, k * period_ns, k * period_ns / 1e9))
    sources = [r.source for r in records]
    assert set(sources[:100]) == {"pid"}
    assert "pid_fallback" in sources[100:] and "watchdog" not in sources
    jump = np.abs(np.diff([r.applied_pa[0] for r in records[98:110]])).max()
    assert jump <= rig.limits.pressure_slew_pa_per_s * rig.timing.period_s + 1e-6


def test_an_emergency_stop_command_holds_the_safe_pressure_until_reset(single_pam_params: dict) -> None:
    rig, cycle = cycle_of(single_pam_params)
    period_ns = round(rig.timing.period_s * 1e9)
    run_ticks(cycle, 200, period_ns)
    cycle.command(lambda c, t: c.emergency_stop(t, "test stop"))
    stopped = [cycle.step(k, k * period_ns, k * period_ns / 1e9) for k in range(200, 210)]
    assert {r.source for r in stopped} == {"emergency_stop"}
    assert all(np.all(r.applied_pa == rig.limits.safe_pressure_pa) for r in stopped)
    cycle.command(lambda c, t: c.regulator.reset(t))
    after = [cycle.step(k, k * period_ns, k * period_ns / 1e9) for k in range(210, 215)]
    assert {r.source for r in after} == {"pid"}


def test_the_plant_clamps_what_would_leave_the_rig_limits(single_pam_params: dict) -> None:
    rig, cycle = cycle_of(single_pam_params)
    assert cycle._plant_clamp(np.array([1e9])).tolist() == [rig.limits.pressure_max_pa]
    assert cycle._plant_clamp(np.array([np.nan])).tolist() == [rig.limits.safe_pressure_pa]
    assert cycle.plant_clamped == 2


@pytest.mark.parametrize("command", ["ghost", "pid@-1", "pid@nan"])
def test_a_bad_switch_request_is_refused_and_changes_nothing(single_pam_params: dict, command: str) -> None:
    _, cycle = cycle_of(single_pam_params)
    with pytest.raises(ValueError):
        cycle.selector.request(command, 0.0)
    assert cycle.selector.active == "pid" and not cycle.selector.pending


def test_a_flood_of_commands_is_bounded_and_an_emergency_stop_overtakes_it(single_pam_params: dict) -> None:
    from pam_loop.cycle import COMMANDS_PER_TICK, COMMANDS_QUEUED_MAX

    rig, cycle = cycle_of(single_pam_params)
    period_ns = round(rig.timing.period_s * 1e9)
    run_ticks(cycle, 50, period_ns)
    applied: list[int] = []
    accepted = [cycle.command(lambda c, t: applied.append(1)) for _ in range(COMMANDS_QUEUED_MAX + 100)]
    assert accepted.count(True) == COMMANDS_QUEUED_MAX and cycle.commands_dropped == 100
    written = cycle.request_stop("operator stop")
    record = cycle.step(50, 50 * period_ns, 50 * period_ns / 1e9)
    assert written.is_set() and record.source == "emergency_stop"
    assert record.applied_pa.tolist() == [rig.limits.safe_pressure_pa]
    assert len(applied) == COMMANDS_PER_TICK  # the flood: a few a tick, the stop not behind it


@pytest.mark.parametrize(
    ("options", "culprit"),
    [
        (("abc", -1, 0.0), "loop.rt_priority"),
        ((1, -1, 0.0), "loop.rt_priority"),
        ((500, -1, 0.0), "loop.rt_priority"),
        ((True, -1, 0.0), "loop.rt_priority"),
        ((0, 1.5, 0.0), "loop.cpu"),
        ((0, 99, 0.0), "loop.cpu"),
        ((0, -1, "abc"), "loop.stall_limit_s"),
        ((0, -1, 0.001), "loop.stall_limit_s"),
        ((0, -1, float("nan")), "loop.stall_limit_s"),
        ((0, -1, 11.0), "loop.stall_limit_s"),
    ],
)
def test_bad_loop_options_are_refused_naming_the_parameter(options: tuple, culprit: str) -> None:
    from pam_interfaces.config import ConfigError
    from pam_loop.process import loop_options

    with pytest.raises(ConfigError, match=culprit):
        loop_options(*options, 0.02)
    assert loop_options(50, 0, 0.5, 0.02) == (50, 0, 0.5) and loop_options(0, -1, 0, 0.02) == (0, -1, 0.0)
