"""The in-process tick loop compiled as one numba function, for the runs that can take it (issue 15).

At 1 kHz, 200x real time leaves 5 us per tick: no Python call per tick fits (the Python loop of
`pam_loop.inprocess` spends ~17 us per cylinder tick in sensors, reference, law, regulator and
plant calls). `run_compiled` runs the whole run in one compiled call when the run is one controller
(no standby, no schedule, no `on_tick`) on the numba path, and its model, law and sensors have
compiled forms:

| piece | compiled form |
|---|---|
| models `horizontal_pam`, `cylinder_force`, `dual_pam_arm` | `pam_sim.kernels`: `*_advance` (their own), `*_measure` |
| law `pid` | `pam_control.laws.pid_kernel` |
| law `lqr` (`gains: designed`) | `pam_control.laws.lqr_kernel` |
| law `fuzzy_eso_blf` | `pam_control.laws.fuzzy_eso_kernel` (the law's own kernel, on the law's own arrays) |
| regulator | `pam_control.regulator_kernel` (a copy for this loop only) |
| sensors | noise + quantisation below (no delay: a delayed channel takes the Python loop) |
| reference | the scenario's own scalar `at(t)` per tick, in Python before the loop (0.3-1 us per tick) |

Otherwise `run_compiled` returns None and the Python loop runs: it stays the reference, and this
loop is tested equal to it bit for bit (`test/pam_tools/test_fastloop.py`): per tick the same
operations in the Python loop's order (sensors: position channels, velocity filter, pressure
channels; reference; law, reset at tick 0; regulator check_stale then apply, stamp = now; plant
advance except after the last tick). Sensor noise: the standard normals are drawn before the loop
from a generator seeded as the plant's, in the same blocks (`NormalStream.take`), and consumed in
the order the plant's shared stream hands them out. Quantisation `round(x / r) * r`: Python's
`round` is round-half-even, as `np.rint`, but returns an int: its zero is +0.0 (`rint(-0.3) + 0.0`);
where it raises (NaN, inf) the kernel raises too.

A run that raises inside the compiled loop (a blown-up plant: the kernels raise where Python's math
does) is run again by the Python loop, so its error is the reference's, word for word.

numba's cache does not see a change to a called kernel in another file: the loop is a closure over
a fingerprint of its kernels' sources, which numba hashes into the cache key (`_index_key`), so an
edited kernel recompiles the loop instead of running stale machine code.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pam_control import regulator_kernel
from pam_control.compiled import compiled
from pam_control.laws import fuzzy_eso_kernel, lqr_kernel, pid_kernel
from pam_control.laws.fuzzy_eso import FuzzyEsoBlfKernel
from pam_control.laws.lqr import LqrLaw
from pam_control.laws.pid import PidLaw
from pam_control.reference import ReferenceGenerator
from pam_control.regulator import PressureRegulator
from pam_interfaces.messages import NS_PER_S
from pam_interfaces.units import PA_PER_BAR
from pam_sim import kernels
from pam_sim.models.cylinder_force import CylinderForceModel
from pam_sim.models.dual_pam_arm import DualPamArmModel
from pam_sim.models.horizontal_pam import HorizontalPamModel
from pam_sim.plant import Plant
from pam_sim.sensors import NormalStream, VelocityFilter

_HORIZONTAL, _CYLINDER, _ARM = 0, 1, 2  # model codes (numba reads these globals as constants)
_PID, _FUZZY, _LQR = 0, 1, 2  # law codes
MODEL_NAMES = {"horizontal_pam": _HORIZONTAL, "cylinder_force": _CYLINDER, "dual_pam_arm": _ARM}  # plant.model values
LAW_NAMES = {"pid": _PID, "fuzzy_eso_blf": _FUZZY, "lqr": _LQR}  # controller `law` values with a compiled form
_MODELS: dict[type, int] = {HorizontalPamModel: _HORIZONTAL, CylinderForceModel: _CYLINDER, DualPamArmModel: _ARM}
_LAWS: dict[type, int] = {PidLaw: _PID, FuzzyEsoBlfKernel: _FUZZY, LqrLaw: _LQR}
_FUZZY_X1, _FUZZY_X2, _FUZZY_XE, _FUZZY_U = (fuzzy_eso_kernel.STATE.index(n) for n in ("x1", "x2", "xe", "u"))
_VALVE_A, _VALVE_C = (fuzzy_eso_kernel.CONSTANTS.index(n) for n in ("valve_a", "valve_c"))
_KERNEL_MODULES = (kernels, pid_kernel, fuzzy_eso_kernel, lqr_kernel, regulator_kernel)


def may_compile(parameters: Any, controller: str) -> bool:
    """Whether the rig's model and `controller`'s law have compiled forms (read from the names, before
    anything is built); `run_compiled` makes the final checks on the built objects."""
    try:
        model = parameters["plant"]["model"]
        law = parameters["controllers"][controller]["law"]
    except (KeyError, TypeError):
        return False  # the Python loop builds the run and names what is missing
    return model in MODEL_NAMES and law in LAW_NAMES


def run_compiled(
    plant: Plant,
    law: Any,
    reference: ReferenceGenerator,
    regulator: PressureRegulator,
    ticks: int,
    period_ns: int,
) -> dict[str, Any] | None:
    """The run's arrays (RunResult's fields but `reports`) by the compiled loop, or None when this run
    has no compiled form or raised in it (then the Python loop runs it). `law` ends in the state the
    Python loop leaves it in (its `report()` is the run's); of `regulator` only `counters` is the run's
    (its `applied`, `stale`, `latched`, `decision` stay as built: the copy's state is not written back)."""
    model: Any = plant.model  # a horizontal, cylinder or arm model below (their kernels' private constants)
    model_code, law_code = _MODELS.get(type(model)), _LAWS.get(type(law))
    if model_code is None or law_code is None or getattr(model, "kernel", "") != "numba" or ticks < 1:
        return None
    n_out, n_ch = len(model.outputs), len(model.chambers)
    sensors = plant.common.sensors
    channels = [sensors.channels.get(name, sensors.position) for name in model.outputs] + [sensors.pressure] * n_ch
    if any(sensor.delay_periods for sensor in channels) or len(regulator.applied) != n_ch:
        return None
    if law_code == _FUZZY and (n_out < 2 or n_ch != 1):  # fuzzy_eso_blf reads velocity[1], sends one pressure
        return None
    if law_code == _LQR and (n_out < 2 or n_ch != 2 or law.config.gains != "designed" or not law.k.flags.c_contiguous):
        return None  # lqr: two angles in, two pressures out; the published gains (`paper`) stay Python
    times = np.array([k * period_ns / NS_PER_S for k in range(ticks)])  # the Python loop's t, bit for bit
    at = reference.scenario.at
    try:
        ref_main = [float(at(t)[0]) for t in times.tolist()]
    except Exception:  # a scenario that raises: the Python loop raises it at its tick
        return None
    reference_rows = np.zeros((ticks, reference.outputs))
    reference_rows[:, 0] = ref_main
    std = np.array([sensor.noise_std for sensor in channels], dtype=float)
    resolution = np.array([sensor.resolution for sensor in channels], dtype=float)
    noise = NormalStream(np.random.default_rng(plant.common.seed)).take(ticks * int(np.count_nonzero(std > 0.0)))
    tau = sensors.velocity_filter_s
    velocity_filter = VelocityFilter(n_out, plant.period_s, tau) if tau > 0.0 else None
    filter_alpha = velocity_filter.alpha if velocity_filter is not None else -1.0  # < 0: true velocity
    if model_code == _HORIZONTAL:
        model_constants = model._kernel_constants(plant.dt)  # what its `_advance_kernel` uses for this dt
        model_extra = np.zeros(3)
    elif model_code == _ARM:
        model_constants = model._kernel_constants(plant.dt)
        model_extra = np.array(model._muscle_coefficients, dtype=float)  # as its `_advance_kernel`
    else:  # _CYLINDER
        model_constants = model._constants
        p = model.params
        model_extra = np.array([p.valve_c, p.valve_a, 1.0 + plant.dt * p.valve_b])  # as its `_advance_kernel`
    if law_code == _PID:
        law_state, law_constants = law.kernel_state(), law.kernel_constants()
        law_work, law_sizes, bias, gain = np.zeros(0), np.zeros(3, dtype=np.int64), law.bias, law.gain
    elif law_code == _FUZZY:  # the law's own kernel arrays, updated in place (fuzzy_eso.py keeps them private)
        law_state, law_constants, law_work = law.state, law._constants, law._work
        law_sizes, bias, gain = np.array(law._sizes, dtype=np.int64), np.zeros(1), np.zeros(1)
    else:  # lqr: K, target, the target's pressures; the design model's geometry and muscles (lqr_kernel)
        law_state, law_sizes, bias, gain = np.zeros(1), np.zeros(3, dtype=np.int64), np.zeros(1), np.zeros(1)
        law_constants = np.concatenate([law.k.ravel(), law.target, law.u_target]).astype(float)
        design = law.model
        muscles = [float(getattr(m, name)) for m in design.muscles for name in kernels.MUSCLE_COEFFICIENTS]
        law_work = np.concatenate([design._kernel_constants(plant.period_s), muscles])
    reg_state, reg_params, counters, applied = regulator_kernel.pack(regulator)
    rows = {name: np.empty((ticks, n_out)) for name in ("position", "velocity")}
    rows |= {name: np.empty((ticks, n_ch)) for name in ("setpoint", "applied", "pressure")}
    try:
        _loop()(
            model_code,
            law_code,
            np.array(plant.state, dtype=float),
            np.ascontiguousarray(model_constants, dtype=float),
            model_extra,
            plant.dt,
            plant.substeps,
            std,
            resolution,
            noise,
            filter_alpha,
            plant.period_s,
            times,
            reference_rows[:, 0].copy(),
            law_state,
            np.ascontiguousarray(law_constants, dtype=float),
            law_work,
            law_sizes,
            np.ascontiguousarray(bias, dtype=float),
            np.ascontiguousarray(gain, dtype=float),
            reg_state,
            reg_params,
            counters,
            applied,
            rows["position"],
            rows["velocity"],
            rows["setpoint"],
            rows["applied"],
            rows["pressure"],
        )
    except (ArithmeticError, ValueError):  # a blown-up run: the Python loop raises its own error
        return None
    if law_code == _PID:
        law.load_kernel_state(law_state)
    regulator.counters = regulator_kernel.unpack_counters(counters)
    return {"t_s": times, "reference": reference_rows, **rows}


def _fingerprint() -> int:
    """A hash of the kernels' sources the loop calls (numba's cache key includes it, see the docstring)."""
    digest = hashlib.sha256()
    for module in _KERNEL_MODULES:
        digest.update(Path(module.__file__ or "").read_bytes())
    return int(digest.hexdigest()[:15], 16)


# the kernels the loop calls, bound by `_loop` before it is compiled (numba reads them as globals)
_horizontal_advance: Callable[..., Any] = kernels.horizontal_advance
_cylinder_advance: Callable[..., Any] = kernels.cylinder_advance
_horizontal_measure: Callable[..., Any] = kernels.horizontal_measure
_cylinder_measure: Callable[..., Any] = kernels.cylinder_measure
_pid_reset: Callable[..., Any] = pid_kernel.pid_reset
_pid_tick: Callable[..., Any] = pid_kernel.pid_tick
_fuzzy_tick: Callable[..., Any] = fuzzy_eso_kernel.fuzzy_eso_blf_tick
_arm_advance: Callable[..., Any] = kernels.arm_advance
_arm_measure: Callable[..., Any] = kernels.arm_measure
_lqr_tick: Callable[..., Any] = lqr_kernel.lqr_tick
_ARM_CONSTANT_COUNT = len(kernels.ARM_CONSTANTS)
_check_stale: Callable[..., Any] = regulator_kernel.regulator_check_stale
_apply: Callable[..., Any] = regulator_kernel.regulator_apply


@functools.cache
def _loop() -> Callable[..., None]:
    """The compiled whole-run loop (compiled, or loaded from numba's cache, once per process)."""
    global _horizontal_advance, _cylinder_advance, _horizontal_measure, _cylinder_measure
    global _pid_reset, _pid_tick, _fuzzy_tick, _check_stale, _apply, _arm_advance, _arm_measure, _lqr_tick
    _horizontal_advance, _cylinder_advance = compiled(kernels.horizontal_advance), compiled(kernels.cylinder_advance)
    _horizontal_measure, _cylinder_measure = compiled(kernels.horizontal_measure), compiled(kernels.cylinder_measure)
    _pid_reset, _pid_tick = compiled(pid_kernel.pid_reset), compiled(pid_kernel.pid_tick)
    _fuzzy_tick = compiled(fuzzy_eso_kernel.fuzzy_eso_blf_tick)
    _arm_advance, _arm_measure = compiled(kernels.arm_advance), compiled(kernels.arm_measure)
    _lqr_tick = compiled(lqr_kernel.lqr_tick)
    _check_stale, _apply = compiled(regulator_kernel.regulator_check_stale), compiled(regulator_kernel.regulator_apply)
    fingerprint = _fingerprint()

    def run_ticks(
        model_code: int,
        law_code: int,
        state: np.ndarray,
        model_constants: np.ndarray,
        model_extra: np.ndarray,
        dt: float,
        substeps: int,
        std: np.ndarray,
        resolution: np.ndarray,
        noise: np.ndarray,
        filter_alpha: float,
        period: float,
        times: np.ndarray,
        reference: np.ndarray,
        law_state: np.ndarray,
        law_constants: np.ndarray,
        law_work: np.ndarray,
        law_sizes: np.ndarray,
        bias: np.ndarray,
        gain: np.ndarray,
        reg_state: np.ndarray,
        reg_params: np.ndarray,
        counters: np.ndarray,
        applied: np.ndarray,
        position_rows: np.ndarray,
        velocity_rows: np.ndarray,
        setpoint_rows: np.ndarray,
        applied_rows: np.ndarray,
        pressure_rows: np.ndarray,
    ) -> None:
        """`pam_loop.inprocess`'s loop for one controller, every tick, the rows filled in place."""
        version = fingerprint  # in the closure: part of numba's cache key (module docstring)
        ticks, n_out, n_ch = times.shape[0], position_rows.shape[1], applied.shape[0]
        true_position, true_velocity, true_pressure = np.empty(n_out), np.empty(n_out), np.empty(n_ch)
        estimate, previous = np.zeros(n_out), np.zeros(n_out)  # VelocityFilter
        setpoint = np.empty(n_ch)
        drawn = 0
        for k in range(ticks):
            t = times[k]
            # Plant.measure: true values, then each channel's sensor (noise, quantisation), in channel order
            if model_code == _HORIZONTAL:
                _horizontal_measure(state, model_constants, true_position, true_velocity, true_pressure)
            elif model_code == _CYLINDER:
                _cylinder_measure(state, model_constants, true_position, true_velocity, true_pressure)
            else:  # _ARM
                _arm_measure(state, model_constants, true_position, true_velocity, true_pressure)
            for i in range(n_out + n_ch):
                value = true_position[i] if i < n_out else true_pressure[i - n_out]
                if std[i] > 0.0:
                    value = value + (0.0 + std[i] * noise[drawn])  # Sensor.measure
                    drawn += 1
                if resolution[i] > 0.0:
                    scaled = value / resolution[i]
                    if math.isnan(scaled):  # Python's round(nan) raises
                        raise ValueError("cannot convert float NaN to integer")
                    if math.isinf(scaled):
                        raise OverflowError("cannot convert float infinity to integer")
                    # round-half-even, as Python's round; + 0.0: Python's round gives an int, whose 0 is +0.0
                    # (rint(-0.3) is -0.0: a -0.0 Pa reading, bit-different, seen on the cylinder)
                    value = (np.rint(scaled) + 0.0) * resolution[i]
                if i < n_out:
                    position_rows[k, i] = value
                else:
                    pressure_rows[k, i - n_out] = value
            if filter_alpha >= 0.0:  # VelocityFilter.update_floats
                for i in range(n_out):
                    y = position_rows[k, i]
                    if k > 0:
                        estimate[i] = estimate[i] + filter_alpha * ((y - previous[i]) / period - estimate[i])
                    previous[i] = y
                    velocity_rows[k, i] = estimate[i]
            else:
                for i in range(n_out):
                    velocity_rows[k, i] = true_velocity[i]
            # the law: reset (bumpless) at tick 0, then compute
            if law_code == _PID:
                if k == 0:
                    _pid_reset(law_state, bias[0], gain[0], applied[0])
                y = position_rows[k, 0]
                u = _pid_tick(law_state, law_constants, reference[k] - y, y)
                for i in range(n_ch):
                    setpoint[i] = bias[i] + gain[i] * u
            elif law_code == _LQR:  # LqrLaw: reset does nothing
                out = _lqr_tick(
                    law_constants,
                    law_work[:_ARM_CONSTANT_COUNT],
                    law_work[_ARM_CONSTANT_COUNT:],
                    position_rows[k, 0],
                    position_rows[k, 1],
                    velocity_rows[k, 0],
                    velocity_rows[k, 1],
                )
                setpoint[0], setpoint[1] = out[0], out[1]
            else:  # _FUZZY
                if k == 0:  # FuzzyEsoBlfKernel.reset
                    law_state[_FUZZY_X1] = pressure_rows[k, 0] / PA_PER_BAR
                    law_state[_FUZZY_X2] = law_state[_FUZZY_XE] = 0.0
                    law_state[_FUZZY_U] = applied[0] / PA_PER_BAR * law_constants[_VALVE_C] / law_constants[_VALVE_A]
                out = _fuzzy_tick(
                    law_state,
                    law_constants,
                    law_work,
                    law_sizes[0],
                    law_sizes[1],
                    law_sizes[2],
                    pressure_rows[k, 0],
                    reference[k],
                    velocity_rows[k, 1],
                )
                setpoint[0] = out[0]
            # the regulator (stamp = now), then the plant
            _check_stale(reg_state, reg_params, counters, applied, t)
            _apply(reg_state, reg_params, counters, applied, setpoint, t, t)
            for i in range(n_ch):
                setpoint_rows[k, i] = setpoint[i]
                applied_rows[k, i] = applied[i]
            if k < ticks - 1:
                if model_code == _HORIZONTAL:
                    state = _horizontal_advance(state, model_constants, applied[0], dt, substeps)
                elif model_code == _ARM:
                    state = _arm_advance(state, model_constants, model_extra, applied[0], applied[1], dt, substeps)
                else:  # _CYLINDER
                    u_command = model_extra[0] / model_extra[1] * applied[0] / PA_PER_BAR
                    state = _cylinder_advance(state, model_constants, u_command, dt, model_extra[2], substeps)
        if version < 0:  # never: keeps `version` live
            raise ValueError("bad fingerprint")

    return compiled(run_ticks)
