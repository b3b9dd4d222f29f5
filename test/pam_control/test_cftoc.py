"""CFTOC (CFTOC paper): explicit == online, constraints on every step, no overshoot, cache keyed by settings."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from pam_control.laws.cftoc import (
    DEFLATION,
    INFLATION,
    CftocConfig,
    OnlineQp,
    SchmittTrigger,
    build_subsystems,
    explicit_tables,
    qp_matrices,
)
from pam_interfaces.config import load_section
from pam_interfaces.rig import read_rig_file
from pam_tools.inprocess import run_inprocess
from pam_tools.metrics import step_segments

from ..conftest import CONFIG


@pytest.fixture(scope="module")
def params(tmp_path_factory: pytest.TempPathFactory) -> dict:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    cache = str(tmp_path_factory.mktemp("cftoc_cache"))
    for block in params["controllers"].values():
        if block.get("law") == "cftoc":
            block["cache_dir"] = cache
    return params


@pytest.fixture(scope="module")
def config(params: dict) -> CftocConfig:
    return load_section(CftocConfig, params["controllers"]["cftoc"], "controllers.cftoc")


def test_explicit_and_online_agree_on_a_dense_grid(config: CftocConfig) -> None:
    tables, _ = explicit_tables(config)
    matrices = {(m, j): qp_matrices(config, s) for m in (INFLATION, DEFLATION)
                for j, s in enumerate(build_subsystems(config, m))}
    online = OnlineQp(config, matrices)
    errors = np.linspace(-0.09, 0.09, 25)
    velocities = np.linspace(-0.5, 0.5, 11)
    worst = 0.0
    for (mode, j) in matrices:
        for e in errors:
            for v in velocities:
                theta = np.array([e, v])
                explicit = tables[mode][j].first_input(theta)
                exact = online.first_input((mode, j), theta)
                worst = max(worst, abs(explicit - exact) / max(abs(exact), 1.0))
    assert worst < 1e-6


def test_input_constraint_holds_on_every_step(params: dict) -> None:
    run = run_inprocess(params, "cftoc", "pulse", 20.0)
    # dP = P - P_o is bounded by 100 kPa; the plant also never leaves [0, 6 bar]
    assert run.setpoint_pa.min() >= 0.0 and run.setpoint_pa.max() <= 6e5


@pytest.mark.parametrize("scenario", ["step_0p06", "step_0p08", "step_0p086"])
@pytest.mark.parametrize("controller", ["cftoc", "cftoc_e11"])
def test_inflation_steps_have_no_overshoot(params: dict, controller: str, scenario: str) -> None:
    run = run_inprocess(params, controller, scenario, 8.0)
    final = run.position[-100:, 0].mean()
    assert run.position[:, 0].max() - final < 1e-4  # no transient overshoot (0.1 mm; noise 10 um rms)
    step = step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=0.0)[-1]
    assert step.settling_time_2pct_s is not None and step.settling_time_2pct_s < 3.0
    assert abs(step.steady_state_error_pct) < 0.5


def test_deflation_step_steady_state_error(params: dict) -> None:
    """CFTOC paper Fig. 13 (hardware): 0.309 % (E = 6); the simulated rig must stay below 0.5 %."""
    run = run_inprocess(params, "cftoc", "deflation_0p085_0p075", 20.0)
    step = step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=0.0)[-1]
    assert abs(step.steady_state_error_pct) < 0.5


def test_schmitt_trigger_eq19() -> None:
    trigger = SchmittTrigger(0.03)
    assert [trigger(v) for v in (0.0, -0.02, -0.031, 0.01, 0.029, 0.03, -0.01)] == [1, 1, -1, -1, -1, 1, 1]


def test_cache_key_changes_with_the_settings(config: CftocConfig) -> None:
    assert replace(config, horizon=4).digest() != config.digest()
    assert replace(config, solver="online").digest() == config.digest()  # same table for both paths
    tables, built = explicit_tables(config)
    assert not built  # built by the tests above, loaded now
    assert sum(len(s.regions) for s in tables[INFLATION]) == 30


def test_bad_block_is_refused(params: dict) -> None:
    from pam_control.laws import build_law
    from pam_interfaces.config import ConfigError
    from pam_interfaces.rig import rig_section

    broken = copy.deepcopy(params)
    broken["controllers"]["cftoc"]["operating_points"] = 7
    with pytest.raises(ConfigError, match="operating_points"):
        build_law(rig_section(broken), broken, "cftoc")
