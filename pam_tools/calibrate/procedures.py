"""The papers' own identification procedures run on recorded bags, and the excitations they need.

- `pwa`, CFTOC paper Eq. 20-23: per level P the held steps 0 -> P, P -> 0, 0 -> p_max, p_max -> P,
  then 0; gives S, D per mode at each P (the `cftoc` block's PWA tables).
- `hysteresis`, fuzzy-ESO paper Eq. 42/43: u(t) of Eq. 43 as a pressure (a/c bar per valve unit);
  gives the direct inverse hysteresis model (Eq. 9 in the form of Eq. 42).
- `linearizer`, ZN paper: a staircase from p_min to 0.95 p_max; gives the steady states
  (`linearizer_output` / `linearizer_pressure_pa` of a `zn_pid` block).

The excitation is a copy of the rig file with a scenario block `calib_<procedure>` (values
in Pa) and a controller block `open_loop` (law `open_loop`: the scenario's value is the
pressure), made the rig's defaults, so `pam-run <it>` (or `--plant daq --mode realtime` on
hardware) records exactly what the procedure reads. The fits reuse
`pam_tools.calibrate.pwa` (Eq. 22-23 pieces), `pam_tools.calibrate.hysteresis` (the Eq. 42 fit)
and the ZN linearizer's rule (mean of the last samples of each level, rising part only).
"""

from __future__ import annotations

import copy
import hashlib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml

from pam_interfaces.rig import rig_section
from pam_interfaces.units import PA_PER_BAR
from pam_sim.models import build_model
from pam_sim.models.single_pam import SinglePamModel
from pam_tools.calibrate import hysteresis as identify_hysteresis
from pam_tools.calibrate import pwa as identify_pwa
from pam_tools.calibrate.recording import Recording

PROCEDURES = {
    "pwa": "CFTOC paper Eq. 20-23 steps",
    "hysteresis": "fuzzy-ESO paper Eq. 43 excitation",
    "linearizer": "ZN paper staircase",
}
CONTROLLER = "open_loop"
SETTLED_SAMPLES = 20  # samples averaged at the end of a held level (the ZN tool averages 20 readings)


class ProcedureError(ValueError):
    """A bag does not hold the excitation a procedure needs; says what is missing."""


MAX_HOLD_S = 600.0  # s per level: longer holds only make the run longer
MAX_POINTS = 200  # pressure levels (the default PWA grid has 12 at 6 bar)


def pwa_levels(parameters: Mapping[str, Any], points: int | None) -> np.ndarray:
    """Pressure levels of the PWA steps: 50 kPa apart up to 6 bar by default (the identify_pwa tool's grid)."""
    p_max = rig_section(parameters).limits.pressure_max_pa
    if points is None:
        return np.arange(50e3, p_max + 1.0, 50e3)
    return np.linspace(p_max / (points + 1), p_max * points / (points + 1), points)


def excitation_scenario(
    parameters: Mapping[str, Any], procedure: str, hold_s: float | None = None, points: int | None = None
) -> tuple[dict[str, Any], float]:
    """(scenario block, duration s) of a procedure's excitation, values in Pa."""
    rig = rig_section(parameters)
    limits = rig.limits
    if procedure not in PROCEDURES:
        raise ProcedureError(f"unknown procedure {procedure!r} (known: {', '.join(PROCEDURES)})")
    if len(rig.chambers) != 1:
        raise ProcedureError(f"the {procedure} procedure drives one chamber; rig '{rig.name}' has {len(rig.chambers)}")
    if hold_s is not None and not (math.isfinite(hold_s) and 0.0 < hold_s <= MAX_HOLD_S):
        raise ProcedureError(f"--hold must be in (0, {MAX_HOLD_S:g}] s, got {hold_s}")
    fewest = 1 if procedure == "pwa" else 2
    if points is not None and not fewest <= points <= MAX_POINTS:
        raise ProcedureError(f"--points must be in [{fewest}, {MAX_POINTS}], got {points}")
    if procedure == "hysteresis":
        params = parameters["plant"]["params"]
        if "valve_a" not in params or "valve_c" not in params:
            raise ProcedureError(
                f"rig '{rig.name}' has no valve model (plant.params.valve_a, valve_c): the Eq. 43 "
                "excitation is in the fuzzy-ESO valve's input unit"
            )
        gain = params["valve_a"] / params["valve_c"] * PA_PER_BAR  # Pa per valve unit
        # fuzzy-ESO paper Eq. 43: 1.1 + 1.1 sin(0.8 t - pi/2) up to 1.25 pi s, then 1.2 + sin(0.8 t - pi/2),
        # which is the sine_with_offset kind with t0 = (pi/2) / 0.8, A = 1.1, offset 0.2, B = 1 (times the gain)
        omega = 0.8
        block = {
            "kind": "sine_with_offset",
            "amplitude": 1.1 * gain,
            "omega_rad_s": omega,
            "phase_s": math.pi / 2 / omega,
            "switch_s": 1.25 * math.pi,
            "offset": 0.2 * gain,
            "second_amplitude": 1.0 * gain,
        }
        return block, 40.0
    if procedure == "pwa":
        hold = 12.0 if hold_s is None else hold_s
        values: list[float] = [0.0]
        for level in pwa_levels(parameters, points):
            values += [float(level), 0.0, limits.pressure_max_pa, float(level), 0.0]
    else:
        hold = 3.0 if hold_s is None else hold_s
        count = 12 if points is None else points
        values = [float(v) for v in np.linspace(limits.pressure_min_pa, limits.pressure_max_pa * 0.95, count)]
    times = [round(i * hold, 9) for i in range(len(values))]
    return {"kind": "steps", "times_s": times, "values": values}, len(values) * hold


def excitation_rig(
    parameters: Mapping[str, Any], procedure: str, hold_s: float | None = None, points: int | None = None
) -> tuple[dict[str, Any], str]:
    """A copy of the rig parameters with the excitation as its defaults (ROS 2 parameter-file form)."""
    scenario, duration = excitation_scenario(parameters, procedure, hold_s, points)
    rig = rig_section(parameters)
    document = copy.deepcopy(dict(parameters))
    name = f"calib_{procedure}"
    document.setdefault("scenarios", {})[name] = scenario
    document.setdefault("controllers", {})[CONTROLLER] = {
        "law": "open_loop",
        "chamber_bias_pa": [0.0] * len(rig.chambers),
        "chamber_gain": [1.0] * len(rig.chambers),
    }
    document["rig"]["defaults"] = {"controller": CONTROLLER, "scenario": name, "duration_s": duration}
    summary = f"{PROCEDURES[procedure]}, scenario {name}, controller {CONTROLLER}, {duration:g} s"
    return {"/**": {"ros__parameters": document}}, summary


def held_levels(recording: Recording, min_ticks: int = 10) -> list[tuple[int, int, float]]:
    """(first tick, last tick, pressure Pa) of each run of constant applied pressure at least `min_ticks` long.

    A run is constant within 1 Pa; its pressure is its last sample, the level the slew-limited
    approach settled on (the first can be a rounding error short of it: 599999.99999995 Pa)."""
    applied = recording.applied_pa[:, 0]
    runs: list[tuple[int, int, float]] = []
    start = 0
    for k in range(1, len(applied) + 1):
        if k == len(applied) or not abs(applied[k] - applied[start]) <= 1.0:
            if k - start >= min_ticks and np.isfinite(applied[start]):
                runs.append((start, k - 1, float(applied[k - 1])))
            start = k
    return runs


def pwa_from_recording(parameters: Mapping[str, Any], recording: Recording) -> dict[str, list[float]]:
    """CFTOC paper Eq. 22-23 per level from a recorded `excite --procedure pwa` run.

    Inflation (0 -> P): S from the settled contraction (Eq. 22), D = tau S (Eq. 23) with tau the
    63 % time from the step. Deflation (p_max -> P): S from the settled contraction; D = tau S
    with tau from the relaxation P -> 0 that follows the inflation. Eq. 1's force and F_L are the
    rig model's (the rig file, or a fitted copy of it).
    """
    model = cast(SinglePamModel, build_model(parameters["plant"]))  # or one with its Eq. 1 force: checked here
    if not hasattr(model, "contractile_force"):
        raise ProcedureError(
            f"model {parameters['plant'].get('model')!r} has no Eq. 1 contractile force: the "
            "CFTOC identification needs the single-PAM model"
        )
    period = rig_section(parameters).timing.period_s
    p_max = rig_section(parameters).limits.pressure_max_pa
    x = recording.outputs[:, 0]
    runs = held_levels(recording)
    rows: dict[float, dict[str, float]] = {}
    following = [*runs[2:], None] if len(runs) >= 2 else []
    for (prev_first, prev_last, prev_p), (first, last, p), nxt in zip(runs[:-1], runs[1:], following, strict=True):
        del prev_first, first
        settled = float(np.mean(x[last - SETTLED_SAMPLES + 1 : last + 1]))
        start = float(x[prev_last])
        trace = x[prev_last + 1 : last + 1]
        if prev_p == 0.0 and 0.0 < p < p_max:
            s = identify_pwa.apparent_spring(model, p, settled)
            row = rows.setdefault(p, {})
            row["spring_inflation_n_per_m"] = s
            row["damping_inflation_n_s_per_m"] = identify_pwa.time_constant(trace, start, period) * s
            if nxt is not None and nxt[2] == 0.0:
                relax = x[last + 1 : nxt[1] + 1]
                row["tau_relax_s"] = identify_pwa.time_constant(relax, settled, period)
        elif prev_p == p_max and 0.0 < p < p_max:
            rows.setdefault(p, {})["spring_deflation_n_per_m"] = identify_pwa.apparent_spring(model, p, settled)
    keys = ("spring_inflation_n_per_m", "damping_inflation_n_s_per_m", "spring_deflation_n_per_m", "tau_relax_s")
    complete = sorted(p for p, row in rows.items() if all(k in row for k in keys))
    if not complete:
        raise ProcedureError(
            f"{recording.bag}: no complete step sequence (0 -> P, P -> 0, {p_max:g} Pa -> P) held "
            "long enough; record `pam-identify excite --procedure pwa`"
        )
    tables: dict[str, list[float]] = {"table_pressure_pa": complete}
    for key in keys[:3]:
        tables[key] = [rows[p][key] for p in complete]
    tables["damping_deflation_n_s_per_m"] = [
        rows[p]["tau_relax_s"] * rows[p]["spring_deflation_n_per_m"] for p in complete
    ]
    return tables


def hysteresis_record(recording: Recording) -> identify_hysteresis.Record:
    """The Eq. 42 fit's data from a bag: measured chamber pressure (bar) and the main output (force, N)."""
    if not np.all(np.isfinite(recording.measured_pa[:, 0])):
        raise ProcedureError(f"{recording.bag}: ticks without a measured pressure")
    return identify_hysteresis.Record(recording.t_s, recording.measured_pa[:, 0] / PA_PER_BAR, recording.outputs[:, 0])


def hysteresis_from_recording(recording: Recording) -> tuple[Any, float, float]:
    """(InverseHysteresisConfig, fit RMSE bar, online replay RMSE bar) with the identify tool's k_h grid."""
    record = hysteresis_record(recording)
    if float(np.ptp(record.pressure_bar)) < 0.1:
        raise ProcedureError(
            f"{recording.bag}: the measured pressure spans under 0.1 bar; record the Eq. 43 "
            "excitation (`pam-identify excite --procedure hysteresis`)"
        )
    config, rmse = identify_hysteresis.fit(record, np.linspace(0.005, 0.06, 23))
    return config, rmse, identify_hysteresis.replay_rmse(config, record)


def write_hysteresis(path: Path, config: Any, rig_file: Path, bag: Path, rmse: float, online: float) -> None:
    """The YAML the fuzzy-ESO law loads, as `python -m pam_tools.calibrate.hysteresis --out` writes it."""
    digest = hashlib.sha256(Path(rig_file).read_bytes()).hexdigest()[:16]
    document = {
        "inverse_hysteresis": {
            "k_h": config.k_h,
            "thresholds": list(config.thresholds),
            "poly": list(config.poly),
            "weights": list(config.weights),
        },
        "identification": {
            "rig_file": str(rig_file),
            "rig_sha256_16": digest,
            "bag": str(bag),
            "excitation": "fuzzy-ESO paper Eq. 43 (recorded)",
            "rmse_bar": rmse,
            "online_rmse_bar": online,
        },
    }
    path.write_text(
        "# Written by `pam-identify hysteresis`; do not edit by hand.\n" + yaml.safe_dump(document, sort_keys=False)
    )


def linearizer_from_recording(recording: Recording) -> tuple[list[float], list[float]]:
    """ZN static linearizer: settled output at each held pressure level, the strictly rising part."""
    runs = held_levels(recording, min_ticks=2 * SETTLED_SAMPLES)
    if len(runs) < 2:
        raise ProcedureError(
            f"{recording.bag}: fewer than two held pressure levels; record the staircase "
            "(`pam-identify excite --procedure linearizer`)"
        )
    x = recording.outputs[:, 0]
    outputs = [float(np.mean(x[last - SETTLED_SAMPLES + 1 : last + 1])) for _, last, _ in runs]
    pressures = [p for _, _, p in runs]
    keep = [0] + [i for i in range(1, len(outputs)) if outputs[i] > outputs[i - 1]]
    return [outputs[i] for i in keep], [pressures[i] for i in keep]
