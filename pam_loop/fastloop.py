"""The loop's tick (`pam_loop.cycle.LoopCycle.step`) compiled by numba, for the runs that can take it.

At 1 kHz, 200x real time leaves 5 us per tick: no Python call per tick fits (the Python tick of
`pam_loop.cycle`, which `pam_loop.inprocess` runs, spends ~20 us per cylinder tick in sensors,
reference, law, regulator and plant calls). `run_compiled` runs the whole run in one compiled call
when the run is one controller (no standby, no schedule, no `on_tick`) on the numba path, and its
model, law and sensors have compiled forms:

| piece | compiled form |
|---|---|
| models `horizontal_pam`, `cylinder_force`, `dual_pam_arm` | `pam_sim.kernels`: `*_advance` (their own), `*_measure` |
| law `pid` | `pam_control.laws.pid_kernel` |
| law `lqr` (`gains: designed`) | `pam_control.laws.lqr_kernel` |
| law `fuzzy_eso_blf` | `pam_control.laws.fuzzy_eso_kernel` (the law's own kernel, on the law's own arrays) |
| regulator | `pam_control.regulator_kernel` |
| sensors | noise + quantisation below (no delay: a delayed channel takes the Python loop) |
| reference | the scenario's own scalar `at(t)` per tick, in Python before the loop (0.3-1 us per tick) |

Otherwise `run_compiled` returns None and the Python loop runs: it stays the reference, and this
loop is tested equal to it bit for bit (`test/pam_tools/test_fastloop.py`): per tick the steps of
`LoopCycle.step` in its order, each under a comment naming it (read: the model's true values, the
sensors, the velocity filter; the reference; the law, reset at tick 0; the regulator's check_stale
then apply, stamp = now; the plant's clamp; write: the plant advances, except after the last tick).
Sensor noise: the standard normals are drawn before the loop from a generator seeded as the plant's,
in the same blocks (`NormalStream.take`), and consumed in the order the plant's shared stream hands
them out. Quantisation `round(x / r) * r`: Python's `round` is round-half-even, as `np.rint`, but
returns an int: its zero is +0.0 (`rint(-0.3) + 0.0`); where it raises (NaN, inf) the kernel raises too.

The run's built objects become the loop's arrays in `pam_loop.fastloop_arrays`.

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
from pam_control.reference import ReferenceGenerator
from pam_control.regulator import PressureRegulator
from pam_interfaces.messages import NS_PER_S
from pam_interfaces.units import PA_PER_BAR
from pam_loop import fastloop_arrays as arrays
from pam_loop.fastloop_arrays import ARM, CYLINDER, HORIZONTAL, LAW_NAMES, LQR, MODEL_NAMES, PID
from pam_sim import kernels
from pam_sim.plant import Plant

_FUZZY_X1, _FUZZY_X2, _FUZZY_XE, _FUZZY_U = (fuzzy_eso_kernel.STATE.index(n) for n in ("x1", "x2", "xe", "u"))
_VALVE_A, _VALVE_C = (fuzzy_eso_kernel.CONSTANTS.index(n) for n in ("valve_a", "valve_c"))
_KERNEL_MODULES = (kernels, pid_kernel, fuzzy_eso_kernel, lqr_kernel, regulator_kernel, arrays)  # + the codes
_ARM_CONSTANT_COUNT = len(kernels.ARM_CONSTANTS)
_LOW, _HIGH, _SAFE = 0, 1, 2  # the plant's limits array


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
    codes = arrays.compiled_form(plant, law, regulator, ticks)
    if codes is None:
        return None
    model_code, law_code = codes
    times = np.array([k * period_ns / NS_PER_S for k in range(ticks)])  # the Python loop's t, bit for bit
    reference_rows = arrays.reference_rows(reference, times)
    if reference_rows is None:
        return None
    settings, sensors = arrays.sensor_arrays(plant, model_code, law_code, ticks)
    n_out, n_ch = len(plant.model.outputs), len(plant.model.chambers)
    rows = arrays.Rows(*(np.empty((ticks, n)) for n in (n_out, n_out, n_ch, n_ch, n_ch)))
    law_arrays = arrays.law_arrays(law, law_code, plant.period_s)
    regulator_arrays = arrays.RegulatorArrays(*regulator_kernel.pack(regulator))
    limits = regulator.limits
    loop = _loop()
    _start_law(law_code, law_arrays, regulator_arrays.applied)
    try:
        loop(
            settings,
            *arrays.plant_arrays(plant, model_code),
            sensors,
            times,
            reference_rows[:, 0].copy(),
            *law_arrays,
            *regulator_arrays,
            np.array([limits.pressure_min_pa, limits.pressure_max_pa, limits.safe_pressure_pa]),
            *arrays.Work(*(np.zeros(n) for n in (n_out, n_out, n_ch, n_out, n_out, n_ch, n_ch))),
            *rows,
        )
    except (ArithmeticError, ValueError):  # a blown-up run: the Python loop raises its own error
        return None
    if law_code == PID:
        law.load_kernel_state(law_arrays.state)
    regulator.counters = regulator_kernel.unpack_counters(regulator_arrays.counters)
    return {"t_s": times, "reference": reference_rows, **rows._asdict()}


def _start_law(law_code: int, law: arrays.LawArrays, applied: np.ndarray) -> None:
    """`PidLaw.reset` of tick 0, before the loop (compiled, after `_loop`): it reads only the applied
    pressure, the regulator's first, not tick 0's measurement (the fuzzy-ESO law's does: `_fuzzy_start`)."""
    if law_code == PID:
        _pid_reset(law.state, law.bias[0], law.gain[0], applied[0])


def _fingerprint() -> int:
    """A hash of the kernels' sources the loop calls (numba's cache key includes it, see the docstring)."""
    digest = hashlib.sha256()
    for module in _KERNEL_MODULES:
        digest.update(Path(module.__file__ or "").read_bytes())
    return int(digest.hexdigest()[:15], 16)


# --- the kernels the loop calls: the Python functions until `_loop` binds their compiled forms (numba
# reads them as globals when it compiles the loop) ------------------------------------------------------
_horizontal_measure: Callable[..., Any] = kernels.horizontal_measure
_cylinder_measure: Callable[..., Any] = kernels.cylinder_measure
_arm_measure: Callable[..., Any] = kernels.arm_measure
_horizontal_advance: Callable[..., Any] = kernels.horizontal_advance
_cylinder_advance: Callable[..., Any] = kernels.cylinder_advance
_arm_advance: Callable[..., Any] = kernels.arm_advance
_pid_reset: Callable[..., Any] = pid_kernel.pid_reset
_pid_tick: Callable[..., Any] = pid_kernel.pid_tick
_fuzzy_tick: Callable[..., Any] = fuzzy_eso_kernel.fuzzy_eso_blf_tick
_lqr_tick: Callable[..., Any] = lqr_kernel.lqr_tick
_check_stale: Callable[..., Any] = regulator_kernel.regulator_check_stale
_apply: Callable[..., Any] = regulator_kernel.regulator_apply
_KERNELS = (
    "_horizontal_measure",
    "_cylinder_measure",
    "_arm_measure",
    "_horizontal_advance",
    "_cylinder_advance",
    "_arm_advance",
    "_pid_reset",
    "_pid_tick",
    "_fuzzy_tick",
    "_lqr_tick",
    "_check_stale",
    "_apply",
)


# --- the compiled tick. Its steps that call no kernel are plain Python functions, which `_loop` makes
# callable from the compiled loop without numba's memory management (`_nrt=False`: they take arrays and
# write into them; no reference is counted per array per call). Each names its Python counterpart.
def _sense(
    k: int,
    drawn: int,
    settings: arrays.Settings,
    sensors: arrays.SensorArrays,
    true_position: np.ndarray,
    true_velocity: np.ndarray,
    true_pressure: np.ndarray,
    estimate: np.ndarray,
    previous: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    pressure: np.ndarray,
) -> int:
    """`Plant.measure` after the model's true values: each channel's sensor (noise in the plant's stream
    order: position channels, then pressure channels), then the velocity filter, into row `k`. Returns
    the normals drawn so far."""
    n_out = true_position.shape[0]
    std, resolution, noise = sensors.std, sensors.resolution, sensors.noise
    for i in range(n_out + true_pressure.shape[0]):  # Sensor.measure (noisy_quantised) of each channel
        value = true_position[i] if i < n_out else true_pressure[i - n_out]
        if std[i] > 0.0:
            value = value + (0.0 + std[i] * noise[drawn])
            drawn += 1
        if resolution[i] > 0.0:
            value = _quantised(value, resolution[i])
        if i < n_out:
            position[k, i] = value
        else:
            pressure[k, i - n_out] = value
    alpha, period = settings.filter_alpha, settings.period
    for i in range(n_out):  # VelocityFilter.update_floats (alpha < 0: no filter, the true velocity)
        if alpha < 0.0:
            velocity[k, i] = true_velocity[i]
            continue
        y = position[k, i]
        if k > 0:
            estimate[i] = estimate[i] + alpha * ((y - previous[i]) / period - estimate[i])
        previous[i] = y
        velocity[k, i] = estimate[i]
    return drawn


def _quantised(value: float, resolution: float) -> float:
    """`round(value / resolution) * resolution` as `Sensor.measure` rounds (raising where Python's `round` does)."""
    scaled = value / resolution
    if math.isnan(scaled):  # Python's round(nan) raises
        raise ValueError("cannot convert float NaN to integer")
    if math.isinf(scaled):
        raise OverflowError("cannot convert float infinity to integer")
    # round-half-even, as Python's round; + 0.0: Python's round gives an int, whose 0 is +0.0
    # (rint(-0.3) is -0.0: a -0.0 Pa reading, bit-different, seen on the cylinder)
    return (np.rint(scaled) + 0.0) * resolution


def _fuzzy_start(k: int, state: np.ndarray, constants: np.ndarray, pressure: float, applied: np.ndarray) -> None:
    """`FuzzyEsoBlfKernel.reset` at tick 0: the observer at the measured pressure, u at the applied one."""
    if k == 0:
        state[_FUZZY_X1] = pressure / PA_PER_BAR
        state[_FUZZY_X2] = state[_FUZZY_XE] = 0.0
        state[_FUZZY_U] = applied[0] / PA_PER_BAR * constants[_VALVE_C] / constants[_VALVE_A]


def _chamber_pressures(u: float, bias: np.ndarray, gain: np.ndarray, setpoint: np.ndarray) -> None:
    """`PidLaw.compute`'s setpoint: one pressure per chamber, bias + gain x u."""
    for i in range(setpoint.shape[0]):
        setpoint[i] = bias[i] + gain[i] * u


def _plant_clamp(applied: np.ndarray, limits: np.ndarray, output: np.ndarray) -> None:
    """`LoopCycle._plant_clamp`: the plant's own limit once more (NaN: the safe pressure), the same comparisons."""
    low, high = limits[_LOW], limits[_HIGH]
    for i in range(applied.shape[0]):
        if not low <= applied[i] <= high:  # NaN too
            _clamp_out_of_range(applied, limits, output)
            return
        output[i] = applied[i]


def _clamp_out_of_range(applied: np.ndarray, limits: np.ndarray, output: np.ndarray) -> None:
    """`LoopCycle._plant_clamp` past its range check: every value clamped, or all safe if one is not finite."""
    low, high = limits[_LOW], limits[_HIGH]
    finite = True
    for i in range(applied.shape[0]):
        finite = finite and math.isfinite(applied[i])
    for i in range(applied.shape[0]):
        value = applied[i]
        if not finite:
            output[i] = limits[_SAFE]
        else:  # Python's min(max(value, low), high)
            bounded = low if low > value else value
            output[i] = high if high < bounded else bounded


def _add_rows(k: int, setpoint: np.ndarray, output: np.ndarray, setpoints: np.ndarray, applied: np.ndarray) -> None:
    """`inprocess.arrays.Rows.add` of the tick's setpoint and applied pressure, element by element: a row
    view per tick (`rows[k] = ...`, its reference counts) made the cylinder's compiled run 14 % slower."""
    for i in range(setpoint.shape[0]):
        setpoints[k, i] = setpoint[i]
        applied[k, i] = output[i]


_STEPS = (_sense, _quantised, _chamber_pressures, _fuzzy_start, _clamp_out_of_range, _plant_clamp, _add_rows)


def _bind_compiled() -> None:
    """The kernels' compiled forms in place of their Python functions, the steps made callable from
    compiled code (numba reads both as globals when it compiles the loop)."""
    module = globals()
    for name in _KERNELS:
        module[name] = compiled(module[name])
    from numba.extending import register_jitable  # numba is imported (and its cache set) by `compiled`

    for step in _STEPS:
        if step is _plant_clamp:  # inlined: called, its range check cost the cylinder's loop about 10 %
            register_jitable(inline="always", fastmath=False, error_model="numpy")(step)
        else:
            register_jitable(fastmath=False, error_model="numpy", _nrt=False)(step)


# one numba function: the run's tick loop, with its kernel calls inlined (see the docstring)
@functools.cache
def _loop() -> Callable[..., None]:
    """The compiled whole-run loop (compiled, or loaded from numba's cache, once per process).

    The kernel calls stay in this one numba function: a step function around them counts a reference to
    each array it takes, every call (the tick took 3x as long), and numba inlines no compiled call."""
    _bind_compiled()
    fingerprint = _fingerprint()

    # one numba function: a step function around the kernel calls costs a reference count per array per call
    def run_ticks(
        settings: arrays.Settings,
        state: np.ndarray,  # arrays.PlantArrays
        constants: np.ndarray,
        extra: np.ndarray,
        sensors: arrays.SensorArrays,
        times: np.ndarray,
        reference: np.ndarray,
        law_state: np.ndarray,  # arrays.LawArrays
        law_constants: np.ndarray,
        law_work: np.ndarray,
        sizes: np.ndarray,
        bias: np.ndarray,
        gain: np.ndarray,
        regulator_state: np.ndarray,  # arrays.RegulatorArrays
        params: np.ndarray,
        counters: np.ndarray,
        applied: np.ndarray,
        limits: np.ndarray,
        true_position: np.ndarray,  # arrays.Work
        true_velocity: np.ndarray,
        true_pressure: np.ndarray,
        estimate: np.ndarray,
        previous: np.ndarray,
        setpoint: np.ndarray,
        output: np.ndarray,
        position: np.ndarray,  # arrays.Rows
        velocity: np.ndarray,
        setpoint_rows: np.ndarray,
        applied_rows: np.ndarray,
        pressure: np.ndarray,
    ) -> None:
        """`pam_loop.cycle.run_ticks` for one controller: every tick `LoopCycle.step`'s steps in its order.

        The arrays come one by one (a field read of a tuple argument counts a reference: 10-15 % of a
        tick), in the order of the named tuples' fields."""
        _ = fingerprint  # in the closure: part of numba's cache key (module docstring)
        model, law_code, dt, substeps = settings.model, settings.law, settings.dt, settings.substeps
        ticks, drawn = times.shape[0], 0
        for k in range(ticks):
            t = times[k]
            # source.measure() (Plant.measure): the model's true values, then the sensors
            if model == HORIZONTAL:
                _horizontal_measure(state, constants, true_position, true_velocity, true_pressure)
            elif model == CYLINDER:
                _cylinder_measure(state, constants, true_position, true_velocity, true_pressure)
            else:  # ARM
                _arm_measure(state, constants, true_position, true_velocity, true_pressure)
            drawn = _sense(
                k, drawn, settings, sensors, true_position, true_velocity, true_pressure, estimate, previous,
                position, velocity, pressure,
            )  # fmt: skip
            # _take_commands: none in an in-process run. reference(t): reference[k], the scenario's at(t)
            # taken before the loop. _select: one controller and no schedule, no switch.
            # _run_laws: the law, reset at tick 0 (alone and with no operator stop, it steers every tick after)
            if law_code == PID:  # PidLaw.compute (its reset at tick 0: before the loop, `_start_law`)
                y = position[k, 0]
                _chamber_pressures(_pid_tick(law_state, law_constants, reference[k] - y, y), bias, gain, setpoint)
            elif law_code == LQR:  # LqrLaw.compute (its reset does nothing)
                design, muscles = law_work[:_ARM_CONSTANT_COUNT], law_work[_ARM_CONSTANT_COUNT:]
                out = _lqr_tick(
                    law_constants, design, muscles, position[k, 0], position[k, 1], velocity[k, 0], velocity[k, 1]
                )
                setpoint[0], setpoint[1] = out[0], out[1]
            else:  # FUZZY: FuzzyEsoBlfKernel.reset, .compute on the law's own arrays
                _fuzzy_start(k, law_state, law_constants, pressure[k, 0], applied)
                out = _fuzzy_tick(
                    law_state, law_constants, law_work, sizes[0], sizes[1], sizes[2], pressure[k, 0], reference[k],
                    velocity[k, 1],
                )  # fmt: skip
                setpoint[0] = out[0]
            # _regulate: the watchdog, then the setpoint through the limits (stamp = now)
            _check_stale(regulator_state, params, counters, applied, t)
            _apply(regulator_state, params, counters, applied, setpoint, t, t)
            _plant_clamp(applied, limits, output)  # _plant_clamp
            if k < ticks - 1:  # _write (Plant.advance); nothing after the last tick (inprocess._RunPlant)
                if model == HORIZONTAL:
                    state = _horizontal_advance(state, constants, output[0], dt, substeps)
                elif model == ARM:
                    state = _arm_advance(state, constants, extra, output[0], output[1], dt, substeps)
                else:  # CYLINDER: the valve command of the applied pressure (c / a x p [bar])
                    u_command = extra[0] / extra[1] * output[0] / PA_PER_BAR
                    state = _cylinder_advance(state, constants, u_command, dt, extra[2], substeps)
            _add_rows(k, setpoint, output, setpoint_rows, applied_rows)  # run_ticks' on_tick

    return compiled(run_ticks)
