"""`fuzzy_eso_blf`'s tick compiled (`FuzzyEsoBlfKernel`) against the same functions as plain Python
(`FuzzyEsoBlf`, the pure-Python path).

Fed the same measurements and references (those of a pure-Python default run), the two laws give
the same setpoints bit for bit, the same reports, the same errors.
"""

from __future__ import annotations

import math

import numpy as np

from pam_control.compiled import kernel_override
from pam_control.laws import build_law
from pam_control.laws.fuzzy_eso import FuzzyEsoBlf, FuzzyEsoBlfKernel
from pam_interfaces.rig import read_rig_file, rig_section
from pam_interfaces.signals import Measurement
from pam_loop.inprocess import Tick, run_inprocess
from test.conftest import CONFIG

CONTROLLER = "fuzzy_eso_blf"


def _laws() -> tuple[FuzzyEsoBlf, FuzzyEsoBlf]:
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    rig = rig_section(params)
    with kernel_override("python"):
        reference = build_law(rig, params, CONTROLLER)
    with kernel_override("numba"):
        kernel = build_law(rig, params, CONTROLLER)
    assert type(reference) is FuzzyEsoBlf and type(kernel) is FuzzyEsoBlfKernel
    return reference, kernel  # type: ignore[return-value]


def _recorded(duration_s: float) -> list[Tick]:
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    ticks: list[Tick] = []
    run_inprocess(params, CONTROLLER, "experiment_1", duration_s, on_tick=ticks.append, kernel="python")
    return ticks


def _same_bits(a: list[float] | np.ndarray, b: list[float] | np.ndarray) -> bool:
    return np.array_equal(np.asarray(a, dtype=float).view(np.uint64), np.asarray(b, dtype=float).view(np.uint64))


def test_kernel_tick_gives_the_python_setpoints_bit_for_bit() -> None:
    ticks = _recorded(4.0)
    python, kernel = _laws()
    for law in (python, kernel):
        law.reset(ticks[0].measurement, np.zeros(1))
    a = np.array([python.compute(t.t_ns * 1e-9, t.measurement, t.reference)[0] for t in ticks])
    b = np.array([kernel.compute(t.t_ns * 1e-9, t.measurement, t.reference)[0] for t in ticks])
    assert np.array_equal(a, np.array([t.setpoints[CONTROLLER][0] for t in ticks]))  # the recorded run
    assert _same_bits(a, b)
    assert np.ptp(a) > 1.0e5
    assert _same_bits(python.theta, kernel.theta) and np.any(python.theta != 0.0)
    assert python.report() == kernel.report()
    assert python.violations == kernel.violations and python.steps == kernel.steps == len(ticks)


def test_reset_is_bumpless_alike() -> None:
    ticks = _recorded(1.0)
    python, kernel = _laws()
    for law in (python, kernel):
        for tick in ticks[:500]:
            law.compute(0.0, tick.measurement, tick.reference)
        law.reset(ticks[500].measurement, np.array([1.5e5]))
    a = [python.compute(0.0, t.measurement, t.reference)[0] for t in ticks[500:]]
    b = [kernel.compute(0.0, t.measurement, t.reference)[0] for t in ticks[500:]]
    assert _same_bits(a, b)


def test_nan_measurement_propagates_alike() -> None:
    """A NaN pressure (or piston velocity) poisons both laws the same way: NaN setpoints from then on."""
    ticks = _recorded(0.3)
    for field, index in (("pressure_pa", 0), ("velocity", 1)):
        python, kernel = _laws()
        out = {"python": [], "kernel": []}
        for k, tick in enumerate(ticks):
            m = tick.measurement
            if k == 150:
                values = {name: getattr(m, name).copy() for name in ("position", "velocity", "effort", "pressure_pa")}
                values[field][index] = math.nan
                m = Measurement(**values)
            out["python"].append(python.compute(0.0, m, tick.reference)[0])
            out["kernel"].append(kernel.compute(0.0, m, tick.reference)[0])
        a, b = np.array(out["python"]), np.array(out["kernel"])
        assert np.array_equal(np.isnan(a), np.isnan(b)), field
        assert np.isnan(a[150:]).all() and not np.isnan(a[:150]).any(), field
        assert _same_bits(a, b)
        assert python.report() == kernel.report(), field


def test_an_absurd_pressure_raises_alike() -> None:
    """A 1e200 Pa reading: Python's float `**` raises OverflowError (`(x1 - x1_hat) ** 2`); the compiled
    tick, where IEEE arithmetic gives inf, raises the same error at the same tick."""
    ticks = _recorded(0.12)
    python, kernel = _laws()
    outcomes = []
    for law in (python, kernel):
        for k, tick in enumerate(ticks):
            m = tick.measurement
            if k == 100:
                m = Measurement(m.position, m.velocity, m.effort, np.array([1e200]))
            try:
                law.compute(0.0, m, tick.reference)
            except OverflowError as error:
                outcomes.append((k, str(error)))
                break
    assert outcomes[0] == outcomes[1] and outcomes[0][0] == 100
    assert outcomes[0][1] == "(34, 'Numerical result out of range')"  # Python's own message
