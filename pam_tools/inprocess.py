"""The whole loop in one process, no DDS: the same objects and the same order as the graph.

Per tick k: plant measures -> reference(t_k) -> law -> regulator (watchdog, limits) ->
plant advances one period. A lockstep graph run gives the same numbers as this loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.laws import build_law
from pam_control.reference import load_scenario
from pam_control.regulator import PressureRegulator
from pam_interfaces.rig import rig_section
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


def run_inprocess(parameters: Mapping[str, Any], controller: str, scenario: str, duration_s: float) -> RunResult:
    """Run `controller` on the rig for `duration_s` s of `scenario`; ticks 0..K inclusive."""
    rig = rig_section(parameters)
    period = rig.timing.period_s
    plant = Plant(parameters["plant"], period, rig.timing.integration_step_s)
    law = build_law(rig, parameters, controller)
    reference = load_scenario(parameters, scenario, len(rig.outputs))
    regulator = PressureRegulator(rig.limits, rig.watchdog, len(rig.chambers), period)
    ticks = round(duration_s / period) + 1
    rows: dict[str, list[np.ndarray]] = {k: [] for k in
                                         ("position", "velocity", "reference", "setpoint", "applied", "pressure")}
    times = []
    for k in range(ticks):
        t = k * period
        measurement = plant.measure()
        if k == 0:
            law.reset(measurement, regulator.applied)
        ref = reference(t)
        setpoint = law.compute(t, measurement, ref)
        regulator.check_stale(t)
        applied = regulator.apply(setpoint, t)
        times.append(t)
        rows["position"].append(measurement.position)
        rows["velocity"].append(measurement.velocity)
        rows["reference"].append(ref.position)
        rows["setpoint"].append(setpoint)
        rows["applied"].append(applied)
        rows["pressure"].append(measurement.pressure_pa)
        if k < ticks - 1:
            plant.advance(applied)
    return RunResult(np.array(times), *(np.array(rows[k]) for k in rows))
