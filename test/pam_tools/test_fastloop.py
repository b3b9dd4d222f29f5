"""The compiled in-process loop (`pam_loop.fastloop`) against the Python loop of `pam_loop.inprocess`.

On the numba path a one-controller run of a rig with compiled forms takes the compiled loop;
`loop="python"` makes it take the Python loop (the reference), so the two are compared on the same
kernel path: every array bit for bit (so max abs diff 0 <= 1e-12), the laws' reports and the
regulator's counters equal; and against the pure-Python path (PAM_KERNEL=python), bit for bit too.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import RunResult, Tick, run_inprocess
from test.conftest import CONFIG

RIGS = ("single_pam_horizontal", "cylinder_force", "dual_pam_arm")  # the rigs whose default run has a compiled form
NAN_RIGS = RIGS[:2]  # laws that read the reference (the arm's LQR holds its target)
ARRAYS = ("t_s", "position", "velocity", "reference", "setpoint_pa", "applied_pa", "pressure_pa")
# a plant and sensors off the rig file's: parameters +-20 %, another seed, more noisy channels, the
# velocity filter switched (on for the cylinder's two outputs, off for the horizontal), limits that clip
PERTURBED: dict[str, dict[str, Any]] = {
    "single_pam_horizontal": {
        "plant.params": {"moving_mass_kg": 0.6, "friction_static_n": 12.0, "regulator_time_constant_s": 0.024},
        "plant": {"seed": 7},
        "plant.sensors": {"velocity_filter_s": 0.0, "pressure": {"resolution": 50.0, "noise_std": 30.0}},
        "rig.limits": {"pressure_max_pa": 3.0e5, "pressure_slew_pa_per_s": 1.0e6},
    },
    "cylinder_force": {
        "plant.params": {"moving_mass_kg": 0.96, "contact_stiffness_n_per_m": 1.6e4, "seal_friction_n": 1.2},
        "plant": {"seed": 11},
        "plant.sensors": {"velocity_filter_s": 0.002, "position": {"resolution": 0.01, "noise_std": 0.1}},
        "rig.limits": {"pressure_max_pa": 1.8e5, "pressure_slew_pa_per_s": 2.0e6},
    },
}
PERTURBED["cylinder_force"]["plant.params"] |= {"disturbance_amplitude": 0.3, "disturbance_start_s": 0.5}
PERTURBED["dual_pam_arm"] = {  # the LQR's design model stays the rig file's: the plant is off it by 20 %
    "plant.params": {"upper_mass_kg": 2.4, "lower_mass_kg": 2.4, "joint_damping_n_m_s_per_rad": 0.2},
    "plant": {"seed": 13},
    "plant.sensors": {
        "velocity_filter_s": 0.01,
        "position": {"resolution": 1.0e-4, "noise_std": 2.0e-4},
        "pressure": {"resolution": 100.0, "noise_std": 50.0},
    },
    "rig.limits": {"pressure_max_pa": 4.0e5, "pressure_slew_pa_per_s": 1.0e6},
}


def _python_loop(tick: Tick) -> None:
    """An `on_tick` that records nothing: `run_inprocess` takes its Python loop for it."""


def _params(rig: str, perturbed: bool = False) -> dict[str, Any]:
    params = read_rig_file(CONFIG / f"{rig}.yaml")
    for dotted, values in (PERTURBED[rig] if perturbed else {}).items():
        section = params
        for key in dotted.split("."):
            section = section[key]
        section.update(copy.deepcopy(values))
    return params


def _both(params: dict[str, Any], scenario: str | None, duration_s: float) -> tuple[RunResult, RunResult]:
    """(compiled loop, Python loop) of the rig's default controller on the numba path."""
    defaults = params["rig"]["defaults"]
    scenario = scenario or defaults["scenario"]
    with np.errstate(all="ignore"):  # the NaN case: inf - inf in the Python loop's numpy reads
        compiled = run_inprocess(params, defaults["controller"], scenario, duration_s, kernel="numba")
        python = run_inprocess(params, defaults["controller"], scenario, duration_s, kernel="numba", loop="python")
    assert (compiled.loop, python.loop) == ("compiled", "python")
    return compiled, python


def _assert_same_bits(a: RunResult, b: RunResult) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype == np.float64, name
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), name  # -0.0 vs 0.0 counts too
    assert a.reports == b.reports
    assert a.regulator == b.regulator


@pytest.mark.parametrize("rig", RIGS)
def test_the_default_run_is_the_python_loop_bit_for_bit(rig: str) -> None:
    compiled, python = _both(_params(rig), None, 3.0)
    _assert_same_bits(compiled, python)
    ticks = len(python.t_s)
    assert compiled.regulator["accepted"] == ticks and np.ptp(compiled.position[:, 0]) > 0.0
    assert np.ptp(compiled.pressure_pa) > 1.0e4 and np.ptp(compiled.setpoint_pa) > 1.0e4


@pytest.mark.parametrize("rig", RIGS)
def test_a_perturbed_plant_is_the_python_loop_bit_for_bit(rig: str) -> None:
    params = _params(rig, perturbed=True)
    compiled, python = _both(params, None, 3.0)
    _assert_same_bits(compiled, python)
    default, _ = _both(_params(rig), None, 3.0)
    assert not np.array_equal(default.position, compiled.position)  # the perturbation reached the run
    assert compiled.regulator["clipped"] + compiled.regulator["slew_limited"] > default.regulator["slew_limited"]
    assert np.max(compiled.applied_pa) <= params["rig"]["limits"]["pressure_max_pa"]


@pytest.mark.parametrize("rig", NAN_RIGS)
@pytest.mark.parametrize(("stale_action", "latch"), [("safe", False), ("hold", False), ("safe", True), ("hold", True)])
def test_nan_from_the_law_trips_the_watchdog_alike(rig: str, stale_action: str, latch: bool) -> None:
    """A reference of -1e308 .. 1e308: at t = 0 it is inf * 0 = NaN, so the law's state turns NaN and
    every setpoint after is NaN: rejected, and the watchdog trips (safe, hold or latched)."""
    params = _params(rig)
    params["scenarios"]["overflow"] = {"kind": "sinusoid", "low": -1e308, "high": 1e308, "frequency_hz": 1.0}
    params["rig"]["watchdog"] |= {"stale_action": stale_action, "latch": latch}
    compiled, python = _both(params, "overflow", 0.5)
    _assert_same_bits(compiled, python)
    counters, ticks = compiled.regulator, len(compiled.t_s)
    assert counters["stale_events"] == 1 and np.isnan(compiled.setpoint_pa[5:]).all()
    assert counters["rejected_nonfinite"] + counters["rejected_latched"] + counters["accepted"] == ticks
    assert (counters["rejected_latched"] > 0) == latch
    safe = params["rig"]["limits"]["safe_pressure_pa"]
    if stale_action == "safe" or latch:  # a latched trip is safe whatever the stale action
        assert np.all(compiled.applied_pa[5:] == safe)


def test_the_regulator_copy_reads_time_slack_now(monkeypatch: pytest.MonkeyPatch) -> None:
    """TIME_SLACK_S edited in regulator.py (here: patched) reaches the compiled loop's regulator too:
    numba freezes it into the cached machine code, keyed on regulator_kernel.py only (else a latched NaN
    run gives 249 rejected_latched against the Python loop's 224 with a slack of 0.05 s)."""
    from pam_control import regulator

    monkeypatch.setattr(regulator, "TIME_SLACK_S", 0.05)  # 25 periods of the 500 Hz rig
    params = _params("single_pam_horizontal")
    params["scenarios"]["overflow"] = {"kind": "sinusoid", "low": -1e308, "high": 1e308, "frequency_hz": 1.0}
    params["rig"]["watchdog"] |= {"stale_action": "safe", "latch": True}
    compiled, python = _both(params, "overflow", 0.5)
    _assert_same_bits(compiled, python)
    assert python.regulator["rejected_nonfinite"] == 26 and python.regulator["rejected_latched"] == 224


@pytest.mark.parametrize("rig", RIGS)
def test_the_compiled_loop_is_the_pure_python_path_bit_for_bit(rig: str) -> None:
    """The models' kernels, the regulator's and the laws' (PID, LQR, fuzzy-ESO: one source each, plain
    Python on the pure-Python path): the same operations, the same bits."""
    params = _params(rig)
    defaults = params["rig"]["defaults"]
    compiled = run_inprocess(params, defaults["controller"], defaults["scenario"], 3.0, kernel="numba")
    python = run_inprocess(params, defaults["controller"], defaults["scenario"], 3.0, kernel="python")
    assert (compiled.loop, python.loop) == ("compiled", "python")
    _assert_same_bits(compiled, python)


def test_runs_without_a_compiled_form_take_the_python_loop() -> None:
    params = _params("single_pam_horizontal")
    run = run_inprocess(params, "pid", "steps_10_50mm", 0.2)
    assert run.loop == "compiled"
    assert run_inprocess(params, "pid", "steps_10_50mm", 0.2, kernel="python").loop == "python"
    assert run_inprocess(params, "pid", "steps_10_50mm", 0.2, standby=("zn_pid_paper_gains",)).loop == "python"
    assert run_inprocess(params, "pid", "steps_10_50mm", 0.2, schedule=("pid@0.1",)).loop == "python"
    assert run_inprocess(params, "pid", "steps_10_50mm", 0.2, on_tick=_python_loop).loop == "python"
    assert run_inprocess(params, "pid", "steps_10_50mm", 0.2, loop="python").loop == "python"
    assert run_inprocess(params, "zn_pid_paper_gains", "steps_10_50mm", 0.2).loop == "python"  # no compiled law
    arm = read_rig_file(CONFIG / "dual_pam_arm.yaml")
    assert run_inprocess(arm, "lqr", "raise_shoulder", 0.2).loop == "compiled"
    assert run_inprocess(arm, "lqr_paper_gains", "raise_shoulder", 0.2).loop == "python"  # Eq. 32's gains
    single = read_rig_file(CONFIG / "single_pam.yaml")
    assert run_inprocess(single, "pid", "steps", 0.2).loop == "python"  # no compiled model (loop)
    delayed = _params("single_pam_horizontal")
    delayed["plant"]["sensors"]["position"]["delay_periods"] = 2
    assert run_inprocess(delayed, "pid", "steps_10_50mm", 0.2).loop == "python"


def test_a_blown_up_run_raises_the_python_loops_error() -> None:
    """An explicit position update 5e5 times too stiff for its step: the state overflows within a
    tick; the compiled loop raises, and the run is the Python loop's, its error word for word."""
    params = _params("single_pam_horizontal")
    params["plant"]["params"] |= {"stiffness_n_per_m": 1e9, "damping_n_s_per_m": 1.0, "damping_n_s_per_m_pa": 0.0}
    errors = []
    for on_tick in (None, _python_loop):
        with np.errstate(all="ignore"), pytest.raises((ArithmeticError, ValueError)) as raised:
            run_inprocess(params, "pid", "steps_10_50mm", 1.0, on_tick=on_tick)
        errors.append(f"{raised.type.__name__}: {raised.value}")
    assert errors[0] == errors[1] and errors[0].startswith("OverflowError")


def test_the_lqr_kernel_is_the_law_bit_for_bit() -> None:
    """`lqr_kernel.lqr_tick` against `LqrLaw.compute` over poses the muscles can hold and poses they
    cannot (the target's pressures then), NaN and infinite angles."""
    import math

    from pam_control.compiled import compiled
    from pam_control.laws import build_law, lqr_kernel
    from pam_interfaces.rig import rig_section
    from pam_interfaces.signals import Measurement, Reference
    from pam_sim import kernels

    params = _params("dual_pam_arm")
    law: Any = build_law(rig_section(params), params, "lqr")
    constants = np.concatenate([law.k.ravel(), law.target, law.u_target])
    design = law.model._kernel_constants(0.01)
    muscles = np.array([float(getattr(m, n)) for m in law.model.muscles for n in kernels.MUSCLE_COEFFICIENTS])
    tick = compiled(lqr_kernel.lqr_tick)
    rng = np.random.default_rng(6)
    poses = [rng.uniform(-1.5, 2.5, 4) for _ in range(2000)]
    poses += [np.array([value, 0.5, 0.0, 0.0]) for value in (math.nan, math.inf, -math.inf)]
    poses += [np.array([0.5, value, 0.1, 0.0]) for value in (math.nan, math.inf, -math.inf)]
    held = 0
    zero = Reference(np.zeros(4), np.zeros(4), np.zeros(4))
    for pose in poses:
        measurement = Measurement(
            np.array([*pose[:2], 0.0, 0.0]), np.array([*pose[2:], 0.0, 0.0]), np.zeros(4), np.zeros(2)
        )
        with np.errstate(all="ignore"):
            expected = law.compute(0.0, measurement, zero)
            got = tick(constants, design, muscles, *pose.tolist())
        assert np.array_equal(got.view(np.uint64), expected.view(np.uint64)), pose
        try:
            law.model.equilibrium_pressures(pose[:2])
        except ValueError:
            held += 1
    assert 200 < held < 1800  # both branches, many times


@pytest.mark.parametrize("path", ["python", "compiled"])
def test_the_compiled_plant_clamp_is_the_loops(path: str) -> None:
    """`fastloop._plant_clamp` (inlined into the compiled loop) gives `LoopCycle._plant_clamp`'s values:
    in range unchanged, out of range clamped, any non-finite value all safe."""
    from pam_interfaces.rig import rig_section
    from pam_loop import fastloop
    from pam_loop.cycle import LoopCycle

    rig = rig_section(read_rig_file(CONFIG / "dual_pam_arm.yaml"))
    limits = rig.limits
    loop = LoopCycle.__new__(LoopCycle)  # only its clamp: the limits and the counter
    loop.limits, loop.plant_clamped = limits, 0
    table = np.array([limits.pressure_min_pa, limits.pressure_max_pa, limits.safe_pressure_pa])
    clamp = fastloop._plant_clamp
    if path == "compiled":
        import numba

        fastloop._loop()  # registers the steps for compiled callers

        def in_compiled_code(applied: np.ndarray, bounds: np.ndarray, output: np.ndarray) -> None:
            fastloop._plant_clamp(applied, bounds, output)

        clamp = numba.njit(in_compiled_code)
    high = limits.pressure_max_pa
    for applied in ([1e5, 2e5], [high + 1.0, 2e5], [-1.0, 1e9], [np.nan, 2e5], [1e5, np.inf], [high, 0.0]):
        values = np.array(applied)
        output = np.full(2, -7.0)
        clamp(values, table, output)
        assert output.tolist() == loop._plant_clamp(values).tolist(), applied
