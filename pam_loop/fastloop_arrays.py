"""A run's built objects as the arrays `pam_loop.fastloop`'s compiled loop takes (Python, before the loop).

The compiled loop takes these named tuples' arrays one by one, in field order. The model and law
codes are read by the compiled loop as constants (`pam_loop.fastloop` fingerprints this file).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from pam_control.laws.fuzzy_eso import FuzzyEsoBlfKernel
from pam_control.laws.lqr import LqrLaw
from pam_control.laws.pid import PidLaw
from pam_control.reference import ReferenceGenerator
from pam_control.regulator import PressureRegulator
from pam_sim import kernels
from pam_sim.models.cylinder_force import CylinderForceModel
from pam_sim.models.dual_pam_arm import DualPamArmModel
from pam_sim.models.horizontal_pam import HorizontalPamModel
from pam_sim.plant import Plant
from pam_sim.sensors import NormalStream, VelocityFilter

HORIZONTAL, CYLINDER, ARM = 0, 1, 2  # model codes
PID, FUZZY, LQR = 0, 1, 2  # law codes
MODEL_NAMES = {"horizontal_pam": HORIZONTAL, "cylinder_force": CYLINDER, "dual_pam_arm": ARM}  # plant.model values
LAW_NAMES = {"pid": PID, "fuzzy_eso_blf": FUZZY, "lqr": LQR}  # controller `law` values with a compiled form
_MODELS: dict[type, int] = {HorizontalPamModel: HORIZONTAL, CylinderForceModel: CYLINDER, DualPamArmModel: ARM}
_LAWS: dict[type, int] = {PidLaw: PID, FuzzyEsoBlfKernel: FUZZY, LqrLaw: LQR}


class Settings(NamedTuple):
    model: int  # HORIZONTAL, CYLINDER, ARM
    law: int  # PID, FUZZY, LQR
    dt: float  # the plant's integration step [s]
    substeps: int  # integration steps per period
    filter_alpha: float  # VelocityFilter.alpha; < 0: the model's true velocity
    period: float  # [s]


class PlantArrays(NamedTuple):
    state: np.ndarray  # Plant.state before tick 0 (each advance returns the next)
    constants: np.ndarray  # what the model's `advance` gives its kernel for this dt
    extra: np.ndarray  # the arm's muscle coefficients; the cylinder's valve terms (c, a, 1 + dt b)


class SensorArrays(NamedTuple):
    std: np.ndarray  # per channel (outputs, then chambers): Sensor noise_std
    resolution: np.ndarray  # Sensor resolution (0: none)
    noise: np.ndarray  # the plant's standard normals, drawn before the loop (`pam_loop.fastloop`)


class LawArrays(NamedTuple):
    state: np.ndarray  # pid: kernel_state(); fuzzy: the law's own state; lqr: unused
    constants: np.ndarray  # pid: kernel_constants(); fuzzy: the law's own; lqr: K, target, target pressures
    work: np.ndarray  # fuzzy: the law's own work array; lqr: design model constants, muscles
    sizes: np.ndarray  # fuzzy: plays, polynomial terms, rules (int64)
    bias: np.ndarray  # pid: chamber_bias_pa
    gain: np.ndarray  # pid: chamber_gain


class RegulatorArrays(NamedTuple):
    state: np.ndarray  # regulator_kernel.STATE
    params: np.ndarray  # regulator_kernel.PARAMS
    counters: np.ndarray  # regulator_kernel.COUNTERS (int64)
    applied: np.ndarray  # PressureRegulator.applied


class Work(NamedTuple):
    true_position: np.ndarray
    true_velocity: np.ndarray
    true_pressure: np.ndarray
    estimate: np.ndarray  # VelocityFilter's estimate
    previous: np.ndarray  # VelocityFilter's previous positions
    setpoint: np.ndarray  # the law's, this tick
    output: np.ndarray  # after the plant's clamp: what the plant applies


class Rows(NamedTuple):
    position: np.ndarray  # (ticks, outputs), filled in place
    velocity: np.ndarray
    setpoint: np.ndarray  # (ticks, chambers)
    applied: np.ndarray
    pressure: np.ndarray


def compiled_form(plant: Plant, law: Any, regulator: PressureRegulator, ticks: int) -> tuple[int, int] | None:
    """(model code, law code) if this run has a compiled form: the model, law and sensors have one, the
    law fits the rig's outputs and chambers; None otherwise."""
    model: Any = plant.model
    model_code, law_code = _MODELS.get(type(model)), _LAWS.get(type(law))
    if model_code is None or law_code is None or getattr(model, "kernel", "") != "numba" or ticks < 1:
        return None
    n_out, n_ch = len(model.outputs), len(model.chambers)
    if any(sensor.delay_periods for sensor in channels(plant)) or len(regulator.applied) != n_ch:
        return None
    if law_code == FUZZY and (n_out < 2 or n_ch != 1):  # fuzzy_eso_blf reads velocity[1], sends one pressure
        return None
    if law_code == LQR and (n_out < 2 or n_ch != 2 or law.config.gains != "designed" or not law.k.flags.c_contiguous):
        return None  # lqr: two angles in, two pressures out; the published gains (`paper`) stay Python
    return model_code, law_code


def channels(plant: Plant) -> list[Any]:
    """The plant's sensors in channel order: one per output, then one per chamber."""
    model, sensors = plant.model, plant.common.sensors
    return [sensors.channels.get(name, sensors.position) for name in model.outputs] + [sensors.pressure] * len(
        model.chambers
    )


def reference_rows(reference: ReferenceGenerator, times: np.ndarray) -> np.ndarray | None:
    """The reference of every tick (its first output from the scenario's `at`; the rest 0, as the laws
    with a compiled form read only that), or None if the scenario raises (the Python loop raises it)."""
    at = reference.scenario.at
    try:
        main = [float(at(t)[0]) for t in times.tolist()]
    except Exception:
        return None
    rows = np.zeros((len(main), reference.outputs))
    rows[:, 0] = main
    return rows


def sensor_arrays(plant: Plant, model_code: int, law_code: int, ticks: int) -> tuple[Settings, SensorArrays]:
    """The loop's settings and the sensors' arrays: noise drawn before the loop as the plant's stream
    hands it out (`pam_loop.fastloop`)."""
    sensors = channels(plant)
    std = np.array([sensor.noise_std for sensor in sensors], dtype=float)
    resolution = np.array([sensor.resolution for sensor in sensors], dtype=float)
    noise = NormalStream(np.random.default_rng(plant.common.seed)).take(ticks * int(np.count_nonzero(std > 0.0)))
    tau = plant.common.sensors.velocity_filter_s
    n_out = len(plant.model.outputs)
    alpha = VelocityFilter(n_out, plant.period_s, tau).alpha if tau > 0.0 else -1.0
    settings = Settings(model_code, law_code, plant.dt, plant.substeps, alpha, plant.period_s)
    return settings, SensorArrays(std, resolution, noise)


def plant_arrays(plant: Plant, model_code: int) -> PlantArrays:
    """The model's state and the constants its `advance` gives its kernel (the models' private constants)."""
    model: Any = plant.model
    if model_code == HORIZONTAL:
        constants, extra = model._kernel_constants(plant.dt), np.zeros(3)
    elif model_code == ARM:
        constants, extra = model._kernel_constants(plant.dt), np.asarray(model._muscle_coefficients, dtype=float)
    else:  # CYLINDER
        p = model.params
        constants, extra = model._kernel_constants(), np.array([p.valve_c, p.valve_a, 1.0 + plant.dt * p.valve_b])
    return PlantArrays(np.array(plant.state, dtype=float), np.ascontiguousarray(constants, dtype=float), extra)


def law_arrays(law: Any, law_code: int, period_s: float) -> LawArrays:
    """The law's arrays for its kernel: PID's state and constants (copies, loaded back after the run), the
    fuzzy-ESO law's own arrays (updated in place: fuzzy_eso.py keeps them private), LQR's K and design."""
    no_sizes, unused = np.zeros(3, dtype=np.int64), np.zeros(1)
    if law_code == PID:
        constants = np.ascontiguousarray(law.kernel_constants(), dtype=float)
        bias, gain = np.ascontiguousarray(law.bias, dtype=float), np.ascontiguousarray(law.gain, dtype=float)
        return LawArrays(law.kernel_state(), constants, np.zeros(0), no_sizes, bias, gain)
    if law_code == FUZZY:
        sizes = np.array(law._sizes, dtype=np.int64)
        return LawArrays(law.state, np.ascontiguousarray(law._constants, dtype=float), law._work, sizes, unused, unused)
    design = law.model  # lqr: the design model's geometry and muscles (lqr_kernel)
    constants = np.concatenate([law.k.ravel(), law.target, law.u_target]).astype(float)
    muscles = [float(getattr(m, name)) for m in design.muscles for name in kernels.MUSCLE_COEFFICIENTS]
    work = np.concatenate([design._kernel_constants(period_s), muscles])
    return LawArrays(unused, constants, work, no_sizes, unused, unused)
