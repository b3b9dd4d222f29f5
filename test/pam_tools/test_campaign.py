"""Campaign files: validation, expansion to runs, rows, failing runs, resume, recorded bags."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_interfaces.config import ConfigError
from pam_tools.bags.runs import load_run, run_metrics
from pam_tools.campaign import cli
from pam_tools.campaign.engine import InProcessEngine
from pam_tools.campaign.expand import expand, run_parameters
from pam_tools.campaign.run import execute
from pam_tools.campaign.schema import load_campaign
from pam_tools.campaign.table import read_table
from test.conftest import CONFIG


def write_campaign(tmp_path: Path, body: dict, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"campaign": body}))
    return path


def small(**cases: dict) -> dict:
    return {
        "name": "small",
        "duration_s": 1.0,
        "seed": 11,
        "rigs": {"single_pam": {"file": str(CONFIG / "single_pam.yaml"), "controllers": ["pid"]}},
        "cases": cases or {"nominal": {}},
    }


def test_grid_one_at_a_time_changes_one_key_per_run(tmp_path: Path) -> None:
    body = small(
        mass={
            "perturb": {
                "plant.params.*_kg": {"mode": "relative", "values": [-0.2, 0.2], "one_at_a_time": True},
                "plant.params.load_force_n": {"mode": "scale", "values": [2.0]},
            }
        }
    )
    runs = expand(load_campaign(write_campaign(tmp_path, body)))
    assert len(runs) == 2  # one key (mass_kg) x two values, times the one-value grid of load_force_n
    assert [r.overrides["plant.params.mass_kg"] for r in runs] == pytest.approx([0.84 * 0.8, 0.84 * 1.2])
    assert all(r.overrides["plant.params.load_force_n"] == pytest.approx(8.24) for r in runs)


def test_wildcard_draws_are_seeded_per_key_and_lists_scale_together(tmp_path: Path) -> None:
    spread = {"mode": "relative", "distribution": "uniform", "low": -0.2, "high": 0.2, "exclude": ["*table*"]}
    body = small(spread={"samples": 3, "perturb": {"plant.params.*": spread}})
    path = write_campaign(tmp_path, body)
    first, again = expand(load_campaign(path)), expand(load_campaign(path))
    assert [r.overrides for r in first] == [r.overrides for r in again]  # same file, same draws
    assert len(first) == 3 and first[0].overrides != first[1].overrides
    run = first[0]
    assert "plant.params.table_pressure_pa" not in run.overrides
    factors = run.factors
    assert len(set(factors.values())) == len(factors)  # one draw per key
    assert all(-0.2 <= x <= 0.2 for x in factors.values())
    spring = run.overrides["plant.params.spring_n_per_m"]
    x = factors["plant.params.spring_n_per_m"]
    assert spring[0] == pytest.approx(8370.0 * (1 + x)) and spring[-1] == pytest.approx(8154.0 * (1 + x))


def test_delay_in_seconds_becomes_whole_periods_rounded_up(tmp_path: Path) -> None:
    delay = {"mode": "absolute", "unit": "s", "values": [0.01], "base": 0}
    body = small(delay={"perturb": {"plant.sensors.position.delay_periods": delay}})
    body["rigs"]["ankle"] = {"file": str(CONFIG / "ankle.yaml")}  # 50 Hz: 10 ms -> one 20 ms period
    body["rigs"]["cylinder"] = {"file": str(CONFIG / "cylinder_force.yaml")}  # 1 kHz: 10 periods
    runs = {r.rig: r for r in expand(load_campaign(write_campaign(tmp_path, body)))}
    assert {k: r.overrides["plant.sensors.position.delay_periods"] for k, r in runs.items()} == {
        "single_pam": 1,
        "ankle": 1,
        "cylinder": 10,
    }


def test_a_run_sets_its_overrides_and_creates_only_the_keys_given_a_base(tmp_path: Path) -> None:
    delay = {"mode": "absolute", "unit": "s", "values": [0.01], "base": 0}
    mass = {"mode": "relative", "values": [0.5]}
    body = small(both={"perturb": {"plant.sensors.position.delay_periods": delay, "plant.params.mass_kg": mass}})
    body["noise_seeds"] = [9]
    campaign = load_campaign(write_campaign(tmp_path, body))
    (run,) = expand(campaign)
    assert run.new_keys == ("plant.sensors.position.delay_periods",)
    rig = campaign.rig_parameters["single_pam"]
    params = run_parameters(rig, run)
    assert params["plant"]["sensors"]["position"]["delay_periods"] == 1  # 10 ms at 100 Hz, the key created
    assert params["plant"]["params"]["mass_kg"] == pytest.approx(0.84 * 1.5) and params["plant"]["seed"] == 9
    assert "delay_periods" not in rig["plant"]["sensors"]["position"] and rig["plant"]["params"]["mass_kg"] == 0.84
    # a key the rig lacks that the campaign did not declare (a typo, or a hand-made run): one line naming it
    typo = dataclasses.replace(run, overrides={"plant.params.mass_kgs": 1.0})
    with pytest.raises(ConfigError, match=r"^config key 'plant\.params\.mass_kgs': is not a parameter of this rig$"):
        run_parameters(rig, typo)
    assert dataclasses.replace(run, new_keys=()).digest() == run.digest()  # new_keys follows from the rest


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda b: b.update(seed=-1), "campaign.seed"),
        (lambda b: b["rigs"]["single_pam"].update(controllers=["nope"]), "campaign.rigs.single_pam.controllers"),
        (
            lambda b: b["cases"].update(x={"perturb": {"plant.params.nope": {"mode": "set", "values": [1]}}}),
            "campaign.cases.x.perturb.plant.params.nope",
        ),
        (
            lambda b: b["cases"].update(x={"perturb": {"plant.params.mass_kg": {"mode": "twice", "values": [1]}}}),
            "campaign.cases.x.perturb.plant.params.mass_kg.mode",
        ),
        (
            lambda b: b["cases"].update(x={"perturb": {"plant.params.mass_kg": {"mode": "set"}}}),
            "campaign.cases.x.perturb.plant.params.mass_kg.values",
        ),
        (lambda b: b.update(colour="red"), "campaign.colour"),
    ],
)
def test_bad_campaign_names_the_key(tmp_path: Path, edit, key: str, capsys: pytest.CaptureFixture) -> None:
    body = small()
    edit(body)
    path = write_campaign(tmp_path, body)
    with pytest.raises(ConfigError) as err:
        expand(load_campaign(path))
    assert err.value.key == key
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--engine", "inprocess"]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and key in message and "Traceback" not in message
    assert not (tmp_path / "out").exists()  # nothing ran, nothing written


def test_a_misspelt_pam_kernel_stops_the_campaign_before_it_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Not one failed row per run (a 1000-run campaign of errors): one line naming PAM_KERNEL, exit 2."""
    path = write_campaign(tmp_path, small())
    monkeypatch.setenv("PAM_KERNEL", "numba ")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--engine", "inprocess"]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and "PAM_KERNEL" in message and "'numba '" in message
    assert not (tmp_path / "out").exists()


def test_failing_run_is_a_row_and_the_campaign_goes_on(tmp_path: Path) -> None:
    body = small(
        nominal={},
        broken={"perturb": {"rig.timing.integration_step_s": {"mode": "set", "values": [0.003]}}},
    )
    out = tmp_path / "out"
    rows = cli.run_campaign(load_campaign(write_campaign(tmp_path, body)), out, InProcessEngine(), progress=False)
    by_case = {r["case"]: r for r in rows}
    assert by_case["nominal"]["status"] == "ok" and by_case["nominal"]["rmse"] > 0.0
    assert by_case["broken"]["status"] == "error"
    assert "integration_step_s" in by_case["broken"]["error"] and math.isnan(by_case["broken"]["rmse"])
    summary = (out / "summary.md").read_text()
    assert "single_pam/pid/steps/broken/0" in summary and "integration_step_s" in summary


class CountingEngine(InProcessEngine):
    def __init__(self) -> None:
        self.calls = 0

    def submit(self, fn, *args):
        self.calls += 1
        return super().submit(fn, *args)


@pytest.mark.slow
def test_resume_runs_only_what_is_missing_and_gives_the_same_table(tmp_path: Path) -> None:
    body = small(mass={"perturb": {"plant.params.mass_kg": {"mode": "relative", "values": [-0.2, 0.0, 0.2]}}})
    campaign = load_campaign(write_campaign(tmp_path, body))
    out = tmp_path / "out"
    cli.run_campaign(campaign, out, InProcessEngine(), progress=False)
    complete = (out / "results.csv").read_text()
    lines = complete.splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:-2]) + lines[-2][:40])  # 2 rows lost, one torn
    with pytest.raises(ConfigError, match="--resume"):
        cli.run_campaign(campaign, out, InProcessEngine(), progress=False)
    engine = CountingEngine()
    cli.run_campaign(campaign, out, engine, resume=True, progress=False)
    assert engine.calls == 2
    assert (out / "results.csv").read_text() == complete


@pytest.mark.slow
def test_row_is_a_pure_function_and_record_keeps_the_same_run(tmp_path: Path) -> None:
    body = small(noise={"perturb": {"plant.sensors.position.noise_std": {"mode": "scale", "values": [3.0]}}})
    body["noise_seeds"] = [5, 6]
    campaign = load_campaign(write_campaign(tmp_path, body))
    runs = expand(campaign)
    assert [r.run_id for r in runs] == ["single_pam/pid/steps/noise/0/n5", "single_pam/pid/steps/noise/0/n6"]
    rows = [execute(r, campaign.rig_parameters["single_pam"]) for r in runs]
    again = execute(runs[0], campaign.rig_parameters["single_pam"])
    assert again == rows[0]
    assert rows[0]["rmse"] != rows[1]["rmse"]  # the noise seed is part of the row
    out = tmp_path / "out"
    cli.run_campaign(campaign, out, InProcessEngine(), record=1, progress=False)
    table = read_table(out / "results.csv")
    worst = max(table, key=lambda r: r["rmse"])
    (recorded,) = (out / "record").iterdir()
    assert recorded.name.startswith("0_") and worst["run_id"].replace("/", "_") in recorded.name
    run = load_run(recorded / "bag")
    assert len(run.t_s) == 101
    assert run_metrics(run)["tracking"]["rmse"] == pytest.approx(worst["rmse"], rel=1e-12, abs=0.0)
    assert np.all(np.isfinite(run.applied_pa)) and (recorded / "plot.png").stat().st_size > 0
    context = json.loads((recorded / "context.json").read_text())
    assert context["run_id"] == worst["run_id"]


def test_tune_writes_the_best_trial_as_a_controller_block(tmp_path: Path) -> None:
    from pam_tools.campaign.tune import tune

    body = small(nominal={}, heavy={"perturb": {"plant.params.mass_kg": {"mode": "relative", "values": [0.2]}}})
    body["tune"] = {
        "rig": "single_pam",
        "controller": "pid",
        "trials": 4,
        "parallel": 2,
        "seed": 1,
        "gains": {"kp_pa_per_unit": {"low": 1.0e6, "high": 2.0e8, "log": True}},
        "objective": {"statistic": "max"},
    }
    out = tmp_path / "tune"
    block = tune(load_campaign(write_campaign(tmp_path, body)), out, InProcessEngine(), progress=False)
    trials = (out / "trials.csv").read_text().splitlines()[1:]
    values = {float(line.split(",")[1]): float(line.split(",")[2]) for line in trials}
    assert len(values) == 4
    best_kp = min(values, key=values.get)
    tuned = yaml.safe_load(block)["controllers"]["pid_tuned"]
    assert tuned["kp_pa_per_unit"] == best_kp and 1.0e6 <= best_kp <= 2.0e8
    assert tuned["ki_pa_per_unit_s"] == 1.0e8 and tuned["law"] == "pid"  # the rest of the block unchanged
    table = read_table(out / "results.csv")
    assert len(table) == 4 * 2  # every trial ran both cases
    best_rows = [r for r in table if json.loads(r["overrides"]).get("controllers.pid.kp_pa_per_unit") == best_kp]
    assert max(r["rmse"] for r in best_rows) == pytest.approx(values[best_kp], rel=1e-12)
    assert (out / "history.png").stat().st_size > 0


def test_tune_refuses_a_gain_the_block_lacks(tmp_path: Path) -> None:
    from pam_tools.campaign.tune import tune

    body = small()
    body["tune"] = {"rig": "single_pam", "controller": "pid", "gains": {"kq": {"low": 1.0, "high": 2.0}}}
    with pytest.raises(ConfigError) as err:
        tune(load_campaign(write_campaign(tmp_path, body)), tmp_path / "t", InProcessEngine(), progress=False)
    assert err.value.key == "campaign.tune.gains.kq"


def test_a_brief_excursion_is_a_violation_and_a_runaway_is_unstable(single_pam_params: dict) -> None:
    from pam_loop.inprocess import RunResult
    from pam_tools.campaign.run import metrics_row

    t = np.arange(100) * 0.01
    high = single_pam_params["rig"]["limits"]["output_max"][0]

    def result(y: np.ndarray) -> RunResult:
        column = y[:, None]
        pressure = np.zeros((100, 1))
        return RunResult(t, column, column * 0, column * 0, pressure, pressure, pressure, {}, {"clipped": 3})

    brief = np.full(100, 0.05)
    brief[10:14] = high + 0.01
    row = metrics_row(single_pam_params, result(brief))
    assert (row["output_out_of_range_ticks"], row["violations"], row["unstable"], row["status"]) == (4, 4, False, "ok")
    assert row["pressure_clipped_ticks"] == 3
    runaway = np.linspace(0.05, 2 * high, 100)
    row = metrics_row(single_pam_params, result(runaway))
    assert row["unstable"] and row["status"] == "unstable" and row["violations"] > 10
    nan = brief.copy()
    nan[50] = np.nan
    assert metrics_row(single_pam_params, result(nan))["unstable"]


def test_cli_run_then_summary_rewrites_the_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    body = small(nominal={}, light={"perturb": {"plant.params.mass_kg": {"mode": "relative", "values": [-0.2]}}})
    path = write_campaign(tmp_path, body)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--engine", "inprocess", "--quiet"]) == 0
    first = (out / "summary.md").read_text()
    assert "| single_pam | pid | " in first and "## Per case: median RMSE (worst)" in first
    (out / "summary.md").unlink()
    assert cli.main(["summary", str(path), "--out", str(out)]) == 0
    assert (out / "summary.md").read_text() == first
    assert cli.main(["summary", str(path), "--out", str(tmp_path / "none")]) == 2
    assert "holds no results.csv" in capsys.readouterr().err
