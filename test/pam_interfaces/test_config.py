"""The typed config loader names the culprit key for every kind of bad input."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from pam_interfaces.config import ConfigError, flatten, unflatten
from pam_interfaces.rig import read_rig_file, rig_section

from ..conftest import CONFIG


def test_rig_file_loads_with_units(single_pam_params: dict) -> None:
    rig = rig_section(single_pam_params)
    assert rig.name == "single_pam"
    assert rig.limits.pressure_max_pa == 600000.0
    assert rig.limits.pressure_slew_pa_per_s == 3.0e6  # written 3.0e+6
    assert rig.timing.period_s == pytest.approx(0.01)


@pytest.mark.parametrize(
    ("mutate", "key", "problem"),
    [
        (lambda p: p["rig"]["limits"].pop("pressure_max_pa"), "rig.limits.pressure_max_pa", "missing"),
        (lambda p: p["rig"]["limits"].update(pressure_max_pa="six bar"), "rig.limits.pressure_max_pa", "number"),
        (lambda p: p["rig"]["limits"].update(pressure_max_pa=-1.0), "rig.limits.pressure_max_pa", "> 0.0"),
        (lambda p: p["rig"]["limits"].update(pressure_min_pa=7e5), "rig.limits.pressure_min_pa", "inverted"),
        (lambda p: p["rig"]["timing"].update(mode="fast"), "rig.timing.mode", "one of"),
        (lambda p: p["rig"]["timing"].update(integration_step_s=0.003), "rig.timing.integration_step_s", "divide"),
        (lambda p: p["rig"].update(colour="red"), "rig.colour", "unknown key"),
        (lambda p: p["rig"]["watchdog"].update(stale_periods=2.5), "rig.watchdog.stale_periods", "integer"),
        (lambda p: p["rig"]["limits"].update(output_max=[0.1, 0.2]), "rig.limits.output_max", "one entry"),
        (lambda p: p["rig"]["timing"].update(control_rate_hz=float("nan")), "rig.timing.control_rate_hz", "finite"),
    ],
)
def test_bad_rig_values_name_the_key(single_pam_params: dict, mutate, key: str, problem: str) -> None:
    params = copy.deepcopy(single_pam_params)
    mutate(params)
    with pytest.raises(ConfigError) as err:
        rig_section(params)
    assert err.value.key == key
    assert problem in str(err.value)


def test_flatten_roundtrip(single_pam_params: dict) -> None:
    flat = flatten(single_pam_params)
    assert flat["rig.limits.pressure_max_pa"] == 600000.0
    assert unflatten(flat) == single_pam_params


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        read_rig_file(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_rig_file(bad)


def test_a_key_given_twice_is_refused_in_one_line(tmp_path: Path) -> None:
    """PyYAML would keep the second `mass_kg` (checked, recorded), the nodes' parser the first (run)."""
    text = (CONFIG / "single_pam.yaml").read_text()
    twice = text.replace("        mass_kg: 0.84\n", "        mass_kg: 0.84\n        mass_kg: 84.0\n", 1)
    assert twice != text
    rig = tmp_path / "twice.yaml"
    rig.write_text(twice)
    with pytest.raises(ConfigError) as err:
        read_rig_file(rig)
    message = str(err.value)
    assert "not valid YAML" in message and "key 'mass_kg' is given twice" in message and "\n" not in message
    line = twice.splitlines().index("        mass_kg: 84.0") + 1
    assert f"line {line}," in message


def _leaves(mapping: dict, prefix: str = "") -> list[str]:
    keys = []
    for key, value in mapping.items():
        name = f"{prefix}.{key}" if prefix else key
        keys += _leaves(value, name) if isinstance(value, dict) else [name]
    return keys


def _without(params: dict, dotted: str) -> dict:
    broken = copy.deepcopy(params)
    node = broken
    *parents, leaf = dotted.split(".")
    for part in parents:
        node = node[part]
    del node[leaf]
    return broken


def test_every_required_key_removed_is_named(single_pam_params: dict) -> None:
    """Each leaf of `rig` and `plant.params`: removed -> the error names it (or it has a default)."""
    from pam_sim.models import build_model

    checked = 0
    for section, check in (("rig", rig_section), ("plant", lambda p: build_model(p["plant"]))):
        for key in _leaves(single_pam_params[section], section):
            if section == "plant" and not key.startswith("plant.params."):
                continue
            try:
                check(_without(single_pam_params, key))
            except ConfigError as err:
                assert err.key == key, f"removing {key} blamed {err.key}"
                checked += 1
    assert checked >= 25


def test_every_number_given_a_string_is_named(single_pam_params: dict) -> None:
    for key in _leaves(single_pam_params["rig"], "rig"):
        broken = copy.deepcopy(single_pam_params)
        node = broken
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        if isinstance(node[leaf], (int, float)) and not isinstance(node[leaf], bool):
            node[leaf] = "not a number"
            with pytest.raises(ConfigError) as err:
                rig_section(broken)
            assert err.value.key == key


def test_every_range_violated_is_named(single_pam_params: dict) -> None:
    """Each number of `rig` set far out of range (or NaN): the error names that key, and
    the pressure limits and timeouts have upper bounds too (1e12 is refused, not only -1e12)."""
    import math

    named, numbers = set(), set()
    for key in _leaves(single_pam_params["rig"], "rig"):
        *parents, leaf = key.split(".")
        for bad in (-1e12, 1e12, math.nan):
            broken = copy.deepcopy(single_pam_params)
            node = broken
            for part in parents:
                node = node[part]
            if not isinstance(node[leaf], (int, float)) or isinstance(node[leaf], bool):
                break
            numbers.add(key)
            node[leaf] = bad if isinstance(node[leaf], float) else int(bad) if math.isfinite(bad) else bad
            try:
                rig_section(broken)
            except ConfigError as err:
                assert err.key == key, f"{key} = {bad} blamed {err.key}: {err}"
                named.add(key)
    assert named == numbers and len(numbers) >= 9  # every number of the rig section has a range
    for key in ("limits.pressure_max_pa", "limits.pressure_slew_pa_per_s", "timing.lockstep_timeout_s"):
        broken = copy.deepcopy(single_pam_params)
        section, leaf = key.split(".")
        broken["rig"][section][leaf] = 1e12
        with pytest.raises(ConfigError) as err:
            rig_section(broken)
        assert err.value.key == f"rig.{key}"
