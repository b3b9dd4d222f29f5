"""A model's fast `advance` (its kernel, compiled or as plain Python) is its `step` loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from pam_control.compiled import kernel_override
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.models import build_model
from test.conftest import CONFIG

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")


@pytest.mark.parametrize("path", ["python", "numba"])
@pytest.mark.parametrize("rig", RIGS)
def test_advance_equals_the_step_loop(rig: str, path: str) -> None:
    params = read_rig_file(CONFIG / f"{rig}.yaml")
    with kernel_override(path):
        model = build_model(params["plant"])
    if not hasattr(model, "advance"):
        pytest.skip(f"{rig}: no fast path; Plant loops step()")
    timing = rig_section(params).timing
    substeps = round(timing.period_s / timing.integration_step_s)
    dt = timing.period_s / substeps
    rng = np.random.default_rng(7)
    fast = slow = model.initial_state()
    for _ in range(400):  # 400 periods of random pressures over the whole range
        command = rng.uniform(0.0, 6.0e5, len(model.chambers))
        fast = model.advance(fast, command, dt, substeps)
        for _ in range(substeps):
            slow = model.step(slow, command, dt)
        assert np.array_equal(fast, slow), (fast, slow)
    assert np.all(np.isfinite(fast)) and np.any(fast != model.initial_state())


@pytest.mark.parametrize("rig", RIGS)
def test_measured_floats_are_the_measured_outputs_and_pressures(rig: str) -> None:
    """The plant's per-tick read (`measured_floats`, lists) gives the bits of `measured_outputs` and
    `chamber_pressures` (arrays), along a run of random pressures."""
    params = read_rig_file(CONFIG / f"{rig}.yaml")
    model = build_model(params["plant"])
    timing = rig_section(params).timing
    substeps = round(timing.period_s / timing.integration_step_s)
    dt = timing.period_s / substeps
    rng = np.random.default_rng(8)
    state = model.initial_state()
    for _ in range(200):
        state = model.advance(state, rng.uniform(0.0, 6.0e5, len(model.chambers)), dt, substeps)
        position, velocity, effort, pressures = model.measured_floats(state)
        reference = (*model.measured_outputs(state), model.chamber_pressures(state))
        for floats, array in zip((position, velocity, effort, pressures), reference, strict=True):
            assert all(type(v) is float for v in floats)
            assert np.array_equal(np.array(floats), array), (floats, array)


@pytest.mark.parametrize("path", ["python", "numba"])
def test_cylinder_advance_equals_the_step_loop_with_the_input_disturbance(path: str) -> None:
    """Experiment 2's valve disturbance (0.3 sin(10 pi t) from 15 s; here from 0.1 s) in the fast loop."""
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    params["plant"]["params"].update(disturbance_amplitude=0.3, disturbance_frequency_hz=5.0, disturbance_start_s=0.1)
    with kernel_override(path):
        model = build_model(params["plant"])
    rng = np.random.default_rng(9)
    fast = slow = model.initial_state()
    for _ in range(400):
        command = rng.uniform(0.0, 6.0e5, 1)
        fast = model.advance(fast, command, 0.0005, 2)
        for _ in range(2):
            slow = model.step(slow, command, 0.0005)
        assert np.array_equal(fast, slow), (fast, slow)
    assert fast[0] > 0.1  # the disturbance was on for most of the run
