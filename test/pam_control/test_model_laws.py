"""Computed torque + PID (CoRAnT paper) and LQR (dual-PAM paper) on their rigs, in-process."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pam_control.laws import build_law
from pam_control.laws.lqr import closed_loop_poles, printed_model_rank
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section
from pam_interfaces.signals import Measurement, Reference
from pam_loop.inprocess import run_inprocess
from pam_tools.bags.metrics import settling_time

from ..conftest import CONFIG


@pytest.fixture(scope="module")
def ankle() -> dict:
    return read_rig_file(CONFIG / "ankle.yaml")


@pytest.fixture(scope="module")
def arm() -> dict:
    return read_rig_file(CONFIG / "dual_pam_arm.yaml")


def sinusoid_rmse_deg(params: dict, controller: str, scenario: str) -> float:
    run = run_inprocess(params, controller, scenario, 8.0)
    settled = run.t_s >= 2.0
    return float(np.degrees(np.sqrt(np.mean((run.reference[settled, 0] - run.position[settled, 0]) ** 2))))


def test_computed_torque_pid_tracks_the_papers_sinusoids(ankle: dict) -> None:
    """CoRAnT paper Fig. 5 (hardware): 1.25 deg at 0.5 Hz, 1.76 deg at 1 Hz. Sim: same order."""
    assert sinusoid_rmse_deg(ankle, "computed_torque_pid", "sinusoid_0p5hz") < 2.0
    assert sinusoid_rmse_deg(ankle, "computed_torque_pid", "sinusoid_1hz") < 3.5


def test_compensation_beats_pid_alone(ankle: dict) -> None:
    """CoRAnT paper Fig. 6 ablation: the Eq. 6 compensation at least halves the PID's error."""
    with_ct = sinusoid_rmse_deg(ankle, "computed_torque_pid", "sinusoid_0p5hz")
    alone = sinusoid_rmse_deg(ankle, "computed_torque_pid_no_compensation", "sinusoid_0p5hz")
    assert with_ct < 0.5 * alone


def test_computed_torque_pid_step_error_small_after_transient(ankle: dict) -> None:
    run = run_inprocess(ankle, "computed_torque_pid", "step_minus15", 3.0)
    after = run.t_s >= 2.5
    assert np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0])).max() < 1.0


def step_errors_deg(params: dict, scenario: str) -> tuple[float, float]:
    """CoRAnT paper Fig. 7 figures of a step at 1 s: (max |e| from 0.28 s after it, |e| 2 s after it)."""
    run = run_inprocess(params, "computed_torque_pid", scenario, 3.0)
    after = run.t_s >= 1.0
    t, e = run.t_s[after] - 1.0, np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0]))
    return float(e[t >= 0.28].max()), float(e[np.searchsorted(t, 2.0) - 1])


@pytest.mark.parametrize("scenario", ["step_plus15", "step_minus15"])
def test_computed_torque_pid_step_error_without_a_start_up_integral(ankle: dict, scenario: str) -> None:
    """With the integral from zero at the first activation the errors are 1.35 / 1.26 deg after 0.28 s
    and 0.41 / 0.41 deg at 2 s; with the integral at -0.5 rad s of a bumpless start on [0, 0] bar they
    would be 1.64 / 2.31 and 1.38 / 0.56 (the rest: regulator lag and the model patient's stiffness, docs/papers.md)."""
    after_028, at_2s = step_errors_deg(ankle, scenario)
    assert after_028 < 1.45
    assert at_2s < 0.45


def test_computed_torque_pid_integral_zero_on_first_activation_bumpless_on_a_switch(ankle: dict) -> None:
    law = build_law(rig_section(ankle), ankle, "computed_torque_pid")
    rest = Measurement(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([0.0, 0.0]))
    law.reset(rest, np.array([0.0, 0.0]))  # t = 0: the regulator vents both muscles
    assert law.integral == 0.0
    law.compute(0.0, rest, Reference(np.array([0.0]), np.array([0.0]), np.array([0.0])))
    applied = np.array([3.01e5, 2.99e5])  # inside what the clamped integral can hold
    held = Measurement(np.array([0.0]), np.array([0.0]), np.array([0.0]), applied)
    law.reset(held, applied)  # a switch: standby -> active
    assert law.integral != 0.0
    command = law.compute(1.0, held, Reference(np.array([0.0]), np.array([0.0]), np.array([0.0])))
    assert np.abs(command - applied).max() < 1.0  # Pa


def test_computed_torque_pid_pressures_respect_the_cap(ankle: dict) -> None:
    run = run_inprocess(ankle, "computed_torque_pid", "step_plus15", 3.0)
    assert run.setpoint_pa.max() <= 5.7e5 + 1e-6
    assert run.setpoint_pa.min() >= 0.0


def test_lqr_reaches_the_papers_target_within_5s(arm: dict) -> None:
    """Dual-PAM paper Fig. 2: all four states at target within 5 s, no residual vibration."""
    run = run_inprocess(arm, "lqr", "raise_shoulder", 8.0)
    targets = [0.5266, 0.5255, 0.175, 0.275]
    for i, target in enumerate(targets):
        y = run.position[:, i]
        assert settling_time(run.t_s, y, target, 0.02 * abs(target - y[0])) < 5.0
        tail = y[run.t_s > 6.0]
        assert tail.max() - tail.min() < 1e-4


def test_lqr_design_is_stable_in_discrete_time(arm: dict) -> None:
    law = build_law(rig_section(arm), arm, "lqr")
    assert np.abs(law.closed_loop_poles).max() < 1.0


def settling_times(run, band: float) -> list[float | None]:
    """Settling time of each arm state into `band` x its step, towards the paper's target."""
    targets = [0.5266, 0.5255, 0.175, 0.275]
    return [
        settling_time(run.t_s, run.position[:, i], target, band * abs(target - run.position[0, i]))
        for i, target in enumerate(targets)
    ]


def test_paper_gains_read_in_bar_reproduce_the_paper_at_its_conditions() -> None:
    """Eq. 32 with p [bar] = p_ff - K e_q, at 1 kHz with a near-ideal regulator:
    2 % settling 4.2-5.8 s (5 %: 2.9-4.5 s), the paper's "within 5 s"; pressures below 2.4 bar."""
    arm_paper = read_rig_file(CONFIG / "dual_pam_arm_paper.yaml")
    run = run_inprocess(arm_paper, "lqr_paper_gains", "raise_shoulder", 7.0)
    assert max(settling_times(run, 0.05)) < 5.0
    assert max(settling_times(run, 0.02)) < 6.0
    assert run.applied_pa.max() < 2.4e5


def test_paper_gains_read_as_forces_are_too_slow() -> None:
    """Eq. 29 as printed (K e_q / lambda): slowest pole -0.29 1/s against -0.70 1/s read in bar;
    not settled to 2 % after 7 s even at the paper's conditions (measured: 11.9-15.9 s)."""
    arm_paper = read_rig_file(CONFIG / "dual_pam_arm_paper.yaml")
    rig = rig_section(arm_paper)
    force = build_law(rig, arm_paper, "lqr_paper_gains_force")
    bar = build_law(rig, arm_paper, "lqr_paper_gains")
    assert -0.35 < closed_loop_poles(force).real.max() < -0.25
    assert -0.75 < closed_loop_poles(bar).real.max() < -0.65
    run = run_inprocess(arm_paper, "lqr_paper_gains_force", "raise_shoulder", 7.0)
    assert all(t is None for t in settling_times(run, 0.02))


def test_printed_linear_model_is_not_controllable(arm: dict) -> None:
    """Eq. 26-28 as printed: rank 4 of 8, with Eq. 31's f2 = 0 and with f3 in its place."""
    model = build_law(rig_section(arm), arm, "lqr").model
    assert printed_model_rank(model.params, 0.0) == 4
    assert printed_model_rank(model.params, model.params.muscle_lower.f1) == 4


def test_paper_conditions_rig_has_the_same_arm(arm: dict) -> None:
    """config/dual_pam_arm_paper.yaml differs from the realistic rig only in rate, slew and regulator."""
    paper = read_rig_file(CONFIG / "dual_pam_arm_paper.yaml")
    ours, theirs = dict(arm["plant"]["params"]), dict(paper["plant"]["params"])
    assert ours.pop("regulator_time_constant_s") == 0.03 and theirs.pop("regulator_time_constant_s") == 0.001
    assert ours == theirs
    assert paper["rig"]["timing"]["control_rate_hz"] == 1000.0


@pytest.mark.parametrize(
    ("rig", "law_block"),
    [
        ("single_pam", {"law": "computed_torque_pid"}),
        ("ankle", {"law": "lqr", "target_rad": [0.1, 0.1]}),
    ],
)
def test_law_that_does_not_fit_the_rig_is_refused(rig: str, law_block: dict) -> None:
    params = copy.deepcopy(read_rig_file(CONFIG / f"{rig}.yaml"))
    name = f"{law_block['law']}_misfit"
    params["controllers"][name] = law_block
    with pytest.raises(ConfigError, match=rf"controllers\.{name}"):
        build_law(rig_section(params), params, name)


def test_switch_is_bumpless(ankle: dict) -> None:
    run = run_inprocess(
        ankle, "pid", "sinusoid_0p5hz", 4.0, standby=("computed_torque_pid",), schedule=("computed_torque_pid@2.0",)
    )
    k = int(np.searchsorted(run.t_s, 2.0))
    jump = abs(run.applied_pa[k, 0] - run.applied_pa[k - 1, 0])
    typical = np.median(np.abs(np.diff(run.applied_pa[:, 0])))
    assert jump < 2.0 * typical
    assert jump < 2000.0  # Pa, i.e. 0.02 bar


@pytest.mark.parametrize("rig", ["dual_pam_arm", "dual_pam_arm_paper"])
def test_lqr_designs_on_its_own_model_not_on_the_plant(rig: str) -> None:
    """One way for model-based laws (pam_control.laws): the block's `model`, never `plant`. The shipped
    blocks carry the plant's arm (so K is unchanged); a perturbed plant leaves K alone, a perturbed
    design model moves it."""
    params = read_rig_file(CONFIG / f"{rig}.yaml")
    for name, block in params["controllers"].items():
        if block.get("law") == "lqr":
            assert block["model"] == params["plant"]["params"], name
    nominal = build_law(rig_section(params), params, "lqr").k
    heavier_plant = copy.deepcopy(params)
    heavier_plant["plant"]["params"]["lower_mass_kg"] *= 1.2
    assert np.array_equal(build_law(rig_section(heavier_plant), heavier_plant, "lqr").k, nominal)
    heavier_model = copy.deepcopy(params)
    heavier_model["controllers"]["lqr"]["model"]["lower_mass_kg"] *= 1.2
    moved = build_law(rig_section(heavier_model), heavier_model, "lqr").k
    assert np.max(np.abs(moved - nominal) / np.abs(nominal)) > 0.01


def test_lqr_model_errors_name_the_block() -> None:
    params = read_rig_file(CONFIG / "dual_pam_arm.yaml")
    broken = copy.deepcopy(params)
    broken["controllers"]["lqr"]["model"]["muscle_lower"]["f1"] = -1.0
    with pytest.raises(ConfigError, match=r"controllers\.lqr\.model\.muscle_lower\.f1"):
        build_law(rig_section(broken), broken, "lqr")
    del broken["controllers"]["lqr"]["model"]
    with pytest.raises(ConfigError, match=r"controllers\.lqr\.model"):
        build_law(rig_section(broken), broken, "lqr")
