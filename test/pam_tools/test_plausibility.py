"""Physically impossible rig values are refused in one line naming the key, before anything starts."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

from pam_control.laws import build_law
from pam_control.laws.cftoc import CftocConfig, check_same_muscle
from pam_interfaces.config import ConfigError, load_section
from pam_interfaces.rig import NEUTRAL_BRAID_ANGLE_RAD, max_contraction_m, read_rig_file, rig_section
from pam_sim.models.single_pam import SinglePamModel, SinglePamParams
from pam_sim.plant import Plant
from pam_tools.campaign.expand import RunSpec, run_parameters

from .test_bad_input import RIG, assert_one_line_refusal, in_process


def test_the_neutral_angle_and_the_largest_contraction() -> None:
    assert math.degrees(NEUTRAL_BRAID_ANGLE_RAD) == pytest.approx(54.7356, abs=1e-4)
    assert max_contraction_m(0.305, 0.4363) == pytest.approx(0.110707, abs=1e-6)  # 36.3 % of l0 at 25 deg
    assert max_contraction_m(0.305, NEUTRAL_BRAID_ANGLE_RAD) == pytest.approx(0.0, abs=1e-12)
    model = SinglePamModel(load_section(SinglePamParams, read_rig_file(RIG)["plant"]["params"], "plant.params"))
    assert model.contractile_force(6e5, 0.1107) > 0.0 and model.contractile_force(6e5, 0.1108) == 0.0  # Eq. 1


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (
            ("--set", "plant.params.initial_braid_angle_rad=1.4"),
            ("plant.params.initial_braid_angle_rad", "80.2 deg", "neutral angle 54.7 deg"),
        ),
        (
            ("--controller", "cftoc", "--set", "controllers.cftoc.initial_braid_angle_rad=0.96"),
            ("controllers.cftoc.initial_braid_angle_rad", "neutral angle"),
        ),
        (
            ("--controller", "cftoc", "--set", "controllers.cftoc.nominal_length_m=0.3"),
            (
                "controllers.cftoc.nominal_length_m",
                "0.3 differs from plant.params.nominal_length_m 0.305",
                "model_mismatch",
            ),
        ),
        (
            ("--controller", "cftoc_online", "--set", "plant.params.initial_radius_m=0.025"),
            ("controllers.cftoc_online.initial_radius_m", "plant.params.initial_radius_m 0.025"),
        ),
        (
            ("--set", "plant.params.table_pressure_pa=[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]"),
            ("plant.params.table_pressure_pa", "ends at 6 Pa", "rig.limits.pressure_max_pa 600000", "in bar"),
        ),
    ],
)
def test_pam_run_refuses_an_impossible_muscle_before_start(
    tmp_path: Path, args: tuple[str, ...], words: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    from pam_tools.run.cli import main

    out = tmp_path / "run"
    assert_one_line_refusal(in_process(main, [str(RIG), *args, "--out", str(out)], capsys), *words)
    assert not out.exists()


@pytest.mark.slow
def test_a_mismatch_marked_as_meant_is_built() -> None:
    params = read_rig_file(RIG)
    params["plant"]["params"]["nominal_length_m"] = 0.31
    rig = rig_section(params)
    with pytest.raises(ConfigError, match="model_mismatch"):
        build_law(rig, params, "cftoc")
    params["controllers"]["cftoc"]["model_mismatch"] = True
    assert build_law(rig, params, "cftoc").config.nominal_length_m == 0.305


def test_a_campaign_that_perturbs_the_plant_keeps_the_laws_design() -> None:
    """Robustness cases perturb plant.params (the muscle too): the law keeps the rig file's design."""
    params = read_rig_file(RIG)
    run = RunSpec(
        run_id="r",
        rig="single_pam",
        rig_file=str(RIG),
        controller="cftoc",
        scenario="steps",
        duration_s=1.0,
        case="params_one_at_a_time",
        sample=0,
        noise_seed=None,
        overrides={"plant.params.nominal_length_m": 0.305 * 1.2},
        factors={"plant.params.nominal_length_m": 0.2},
    )
    perturbed = run_parameters(params, run)
    assert perturbed["controllers"]["cftoc"]["model_mismatch"] is True
    assert params["controllers"]["cftoc"]["model_mismatch"] is False  # the rig file's parameters untouched
    sensors_only = run_parameters(params, RunSpec(**{**vars(run), "overrides": {}, "noise_seed": 3}))
    assert sensors_only["controllers"]["cftoc"]["model_mismatch"] is False


def test_an_output_range_past_the_muscles_largest_contraction_is_refused() -> None:
    params = read_rig_file(RIG)
    rig = rig_section(params)
    plant = Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    plant.check_rig(rig)  # the shipped 0.11 m: below the largest contraction 0.1107 m
    for key, value, words in (
        ("output_max", [0.115], "'rig.limits.output_max[0]': 0.115 is above where plant model single_pam holds"),
        ("output_min", [-0.4], "'rig.limits.output_min[0]': -0.4 is below"),
    ):
        bad = copy.deepcopy(params)
        bad["rig"]["limits"][key] = value
        with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
            plant.check_rig(rig_section(bad))
    shorter = copy.deepcopy(params)
    shorter["plant"]["params"]["initial_braid_angle_rad"] = 0.6  # largest contraction 0.0916 m
    plant = Plant(shorter["plant"], rig.timing.period_s, rig.timing.integration_step_s)
    with pytest.raises(ConfigError, match=r"at most 0\.0916"):
        plant.check_rig(rig)


def test_every_shipped_rig_is_plausible() -> None:
    """Every shipped rig's output range is inside its model's, every cftoc block's muscle is the plant's."""
    checked = 0
    for path in sorted(RIG.parent.glob("*.yaml")):
        params = read_rig_file(path)
        if "rig" not in params:
            continue  # an overlay (cylinder_force_hysteresis.yaml)
        rig = rig_section(params)
        Plant(params["plant"], rig.timing.period_s, rig.timing.integration_step_s).check_rig(rig)
        for name, block in params["controllers"].items():
            if block["law"] == "cftoc":
                prefix = f"controllers.{name}"
                config = load_section(CftocConfig, block, prefix)
                assert config.model_mismatch is False
                check_same_muscle(config, params, prefix)
                checked += 1
    assert checked == 3  # single_pam's cftoc, cftoc_e11, cftoc_online
