"""One name per thing: a controller block is named `<law>` or `<law>_<variant>`."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import (
    RENAMED_CONTROLLERS,
    controller_name_fits,
    named_block,
    read_rig_file,
    rig_section,
)

CONFIG = Path(__file__).resolve().parents[2] / "config"
RIGS = sorted(p for p in CONFIG.glob("*.yaml") if "rig" in read_rig_file(p))


def test_the_rule_takes_the_law_or_a_variant_of_it_only() -> None:
    assert controller_name_fits("pid", "pid") and controller_name_fits("pid_fallback", "pid")
    assert not controller_name_fits("pressure_pid", "pid")  # ends in the law's name: another law's
    assert not controller_name_fits("pidx", "pid") and not controller_name_fits("zn_pi", "pid")


@pytest.mark.parametrize("path", RIGS, ids=lambda p: p.stem)
def test_every_shipped_block_is_named_after_its_law(path: Path) -> None:
    params = read_rig_file(path)
    rig = rig_section(params)  # the check itself
    blocks = params["controllers"]
    assert all(controller_name_fits(name, block["law"]) for name, block in blocks.items())
    assert rig.defaults.controller in blocks
    assert not set(blocks) & set(RENAMED_CONTROLLERS)  # no old name left


def test_every_rename_fits_the_rule_and_reaches_a_shipped_block() -> None:
    shipped = {name: block["law"] for path in RIGS for name, block in read_rig_file(path)["controllers"].items()}
    for old, new in RENAMED_CONTROLLERS.items():
        assert old != new
        if new != "open_loop":  # the calibration tools write that block themselves
            assert new in shipped, new
            assert not controller_name_fits(old, shipped[new]), old  # an old name is refused, not taken


def test_an_old_block_name_is_told_its_new_name(single_pam_params: dict) -> None:
    params = copy.deepcopy(single_pam_params)
    params["controllers"]["zn_pi"] = params["controllers"].pop("pid")
    with pytest.raises(ConfigError) as err:
        rig_section(params)
    assert str(err.value).startswith("config key 'controllers.zn_pi': renamed to 'pid'"), str(err.value)


def test_a_block_not_named_after_its_law_is_refused(single_pam_params: dict) -> None:
    params = copy.deepcopy(single_pam_params)
    params["controllers"]["gentle"] = params["controllers"]["pid_fallback"]
    with pytest.raises(
        ConfigError,
        match=r"^config key 'controllers\.gentle': not named after its law "
        r"\(a block of law 'pid' is named 'pid' or 'pid_<variant>'\)",
    ):
        rig_section(params)


def test_asking_for_an_old_name_names_the_new_one(single_pam_params: dict) -> None:
    with pytest.raises(
        ConfigError,
        match=r"^config key 'controllers\.zn_pi_fallback': not in this rig "
        r"\(renamed to 'pid_fallback'; it has: cftoc, ",
    ):
        named_block(single_pam_params, "controllers", "zn_pi_fallback")
    with pytest.raises(ConfigError, match=r"^config key 'controllers\.ghost': not in this rig \(it has: "):
        named_block(single_pam_params, "controllers", "ghost")
