"""A model's fast `advance` (its fine steps in plain floats) is its `step` loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.models import build_model
from test.conftest import CONFIG

RIGS = ("single_pam", "single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force")


@pytest.mark.parametrize("rig", RIGS)
def test_advance_equals_the_step_loop(rig: str) -> None:
    params = read_rig_file(CONFIG / f"{rig}.yaml")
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
