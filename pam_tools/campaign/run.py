"""One campaign run: a pure function of its row (and the rig parameters) -> one results row.

The run goes through `pam_loop.inprocess.run_inprocess` (the lockstep-equivalent loop).
Whatever it raises becomes the row's `error`; it never ends the campaign.

Constraint violations counted per run: ticks where the main output is outside the rig's
plausible range `rig.limits.output_min/max` (where `plant_daq` would stop on hardware),
plus the violations a law reports itself (fuzzy-ESO's barrier bounds, `violations_*`).
Pressure clipping by the regulator is reported apart (`pressure_clipped_ticks`): a law
that saturates its valve on purpose is not violating anything. A run is `unstable` when
a measurement turns non-finite or the output is outside that range during the last 10 %
of the run (it ran away, or still swings out; a brief excursion is a violation only).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from pam_control.compiled import kernel_path
from pam_loop.inprocess import RunResult, Tick, run_inprocess
from pam_tools.bags.metrics import step_segments, tracking
from pam_tools.campaign.expand import RunSpec, run_parameters

SPEC_COLUMNS = (
    "run_id",
    "rig",
    "rig_file",
    "controller",
    "scenario",
    "duration_s",
    "case",
    "sample",
    "noise_seed",
    "overrides",
    "factors",
    "digest",
)
# counts: integers in the table, 0 for a run that raised
COUNT_COLUMNS = (
    "unsettled_steps",
    "output_out_of_range_ticks",
    "law_violations",
    "violations",
    "pressure_clipped_ticks",
    "pressure_slew_limited_ticks",
    "rejected_nonfinite",
    "rejected_wrong_length",
)
METRIC_COLUMNS = (
    "status",
    "error",
    "rmse",
    "max_abs_error",
    "mean_abs_error",
    "iae",
    "overshoot_pct_max",
    "settling_5pct_s_max",
    *COUNT_COLUMNS,
    "unstable",
    "kernel_loop",
    "reports",
)
COLUMNS = SPEC_COLUMNS + METRIC_COLUMNS


def spec_row(run: RunSpec) -> dict[str, Any]:
    """The columns that define a run."""
    return {
        "run_id": run.run_id,
        "rig": run.rig,
        "rig_file": run.rig_file,
        "controller": run.controller,
        "scenario": run.scenario,
        "duration_s": run.duration_s,
        "case": run.case,
        "sample": run.sample,
        "noise_seed": run.noise_seed,
        "overrides": json.dumps(run.overrides, sort_keys=True),
        "factors": json.dumps(run.factors, sort_keys=True),
        "digest": run.digest(),
    }


def simulate(
    run: RunSpec, rig_parameters: Mapping[str, Any], on_tick: Callable[[Tick], None] | None = None
) -> tuple[dict[str, Any], RunResult]:
    """Run it (exceptions propagate); (the rig parameters used, the time series)."""
    params = run_parameters(rig_parameters, run)
    return params, run_inprocess(params, run.controller, run.scenario, run.duration_s, on_tick=on_tick)


def metrics_row(params: Mapping[str, Any], result: RunResult) -> dict[str, Any]:
    """The metric columns of a finished run."""
    t, y, r = result.t_s, result.position[:, 0], result.reference[:, 0]
    track = tracking(t, y, r)
    steps = step_segments(t, y, r)
    limits = params["rig"]["limits"]
    low, high = float(limits["output_min"][0]), float(limits["output_max"][0])
    finite = bool(np.all(np.isfinite(result.position)) and np.all(np.isfinite(result.pressure_pa)))
    outside = (y < low) | (y > high) | ~np.isfinite(y)
    out_of_range = int(np.count_nonzero(outside))
    law_violations = sum(
        int(float(v)) for report in result.reports.values() for k, v in report.items() if k.startswith("violations")
    )
    settling = [s.settling_time_5pct_s for s in steps]
    unstable = (not finite) or bool(np.any(outside[-max(len(y) // 10, 1) :]))
    return {
        "status": "unstable" if unstable else "ok",
        "error": "",
        "rmse": track.rmse,
        "max_abs_error": track.max_abs_error,
        "mean_abs_error": track.mean_abs_error,
        "iae": track.iae,
        "overshoot_pct_max": max((s.overshoot_pct for s in steps), default=math.nan),
        "settling_5pct_s_max": max((s for s in settling if s is not None), default=math.nan),
        "unsettled_steps": sum(s is None for s in settling),
        "output_out_of_range_ticks": out_of_range,
        "law_violations": law_violations,
        "violations": out_of_range + law_violations,
        "pressure_clipped_ticks": result.regulator.get("clipped", 0),
        "pressure_slew_limited_ticks": result.regulator.get("slew_limited", 0),
        "rejected_nonfinite": result.regulator.get("rejected_nonfinite", 0),
        "rejected_wrong_length": result.regulator.get("rejected_wrong_length", 0),
        "unstable": unstable,
        # how it was computed: the kernel path (`pam_control.compiled`: python / numba) and the loop
        # (`RunResult.loop`: python / compiled); the same bits on every path (docs/explanation/numba.md)
        "kernel_loop": f"{kernel_path()}/{result.loop}",
        "reports": json.dumps(result.reports, sort_keys=True),
    }


def failed_row(error: BaseException) -> dict[str, Any]:
    """The metric columns of a run that raised: its error, NaN metrics."""
    row: dict[str, Any] = dict.fromkeys(METRIC_COLUMNS, math.nan)
    first_line = (str(error).strip().splitlines() or [""])[0]
    row.update(
        status="error", error=f"{type(error).__name__}: {first_line}", unstable=False, kernel_loop="", reports="{}"
    )
    row.update(dict.fromkeys(COUNT_COLUMNS, 0))
    return row


def execute(run: RunSpec, rig_parameters: Mapping[str, Any]) -> dict[str, Any]:
    """One results row: the run's spec columns and its metrics, or its error. Never raises."""
    row = spec_row(run)
    try:
        with np.errstate(all="ignore"):
            params, result = simulate(run, rig_parameters)
            row.update(metrics_row(params, result))
    except Exception as error:  # a failing run is a row, never the end of the campaign
        row.update(failed_row(error))
    return row


def execute_batch(runs: list[RunSpec], rig_parameters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Several rows in one task (`rig_parameters` by rig name): fewer scheduler round trips."""
    return [execute(run, rig_parameters[run.rig]) for run in runs]
