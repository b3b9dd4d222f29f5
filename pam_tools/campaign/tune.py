"""`pam-campaign tune`: an optuna study over named gains, each trial a batch of campaign runs.

A trial's runs are the campaign's scenarios x cases x noise seeds on the tuned rig, with
the trial's gains set in the controller block. Trials run in parallel on the engine:
`parallel` trials are asked at once (optuna ask/tell) and their runs submitted as
futures; when a trial's last run finishes it is told and the next trial asked. The
objective (minimised) is the trial's statistic of the metric over its runs, plus
`violation_penalty` x the mean violations per run and `failure_penalty` x the fraction
of runs that raised or went unstable. Writes DIR/trials.csv, DIR/results.csv (every
trial run), DIR/best_controller.yaml (a `controllers:` block to paste into the rig
YAML) and DIR/history.png.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import math
import sys
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pam_interfaces.config import ConfigError, flatten
from pam_tools.campaign.expand import RunSpec, expand
from pam_tools.campaign.run import execute
from pam_tools.campaign.schema import Campaign, Objective, Tune
from pam_tools.campaign.table import TableWriter


def trial_runs(campaign: Campaign, tune: Tune) -> list[RunSpec]:
    """The runs one trial repeats: every (scenario, case, sample, seed) of the tuned rig, once."""
    seen, runs = set(), []
    for run in expand(campaign):
        key = (run.scenario, run.case, run.sample, run.noise_seed)
        if run.rig == tune.rig and key not in seen:
            seen.add(key)
            runs.append(dataclasses.replace(run, controller=tune.controller))
    block = flatten(campaign.rig_parameters[tune.rig]["controllers"][tune.controller])
    for gain in tune.gains:
        if gain not in block:
            raise ConfigError(f"campaign.tune.gains.{gain}", f"is not a value of controllers.{tune.controller}")
    return runs


def with_gains(run: RunSpec, trial: int, controller: str, gains: dict[str, float]) -> RunSpec:
    overrides = {**run.overrides, **{f"controllers.{controller}.{k}": v for k, v in gains.items()}}
    return dataclasses.replace(run, run_id=f"trial{trial}/{run.run_id}", overrides=overrides)


def objective_value(rows: list[dict[str, Any]], objective: Objective) -> float:
    """What the study minimises for one trial (nan when no run gave a finite metric)."""
    values = [r[objective.metric] for r in rows if r["status"] == "ok" and math.isfinite(r[objective.metric])]
    if not values:
        return math.nan
    statistic: dict[str, Callable[[list[float]], Any]] = {
        "median": np.median,
        "p95": lambda v: np.percentile(v, 95),
        "max": np.max,
        "mean": np.mean,
    }
    failures = sum(r["status"] != "ok" for r in rows) / len(rows)
    violations = sum(r["violations"] for r in rows) / len(rows)
    return (
        float(statistic[objective.statistic](values))
        + objective.violation_penalty * violations
        + (objective.failure_penalty * failures)
    )


def best_block(campaign: Campaign, tune: Tune, gains: dict[str, float], value: float, trials: int) -> str:
    """A `controllers:` YAML block, `<controller>_tuned`, ready to paste into the rig file."""
    block = copy.deepcopy(campaign.rig_parameters[tune.rig]["controllers"][tune.controller])
    for key, gain in gains.items():
        node = block
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = float(gain)
    header = (
        f"# pam-campaign tune {campaign.path}: best of {trials} trials (simulation), {tune.objective.statistic} "
        f"{tune.objective.metric} objective {value:.6g}\n# gains searched: {', '.join(tune.gains)}\n"
    )
    return header + yaml.safe_dump({"controllers": {f"{tune.controller}_tuned": block}}, sort_keys=False)


def plot_history(values: list[float], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finite = [v if math.isfinite(v) else np.nan for v in values]
    best = np.fmin.accumulate(np.array(finite, dtype=float))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(range(len(finite)), finite, "o", ms=4, label="trial")
    ax.plot(range(len(best)), best, "-", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tune(campaign: Campaign, out: Path, engine: Any, trials: int | None = None, progress: bool = True) -> str:
    """Run the study; returns the best controller block (also in DIR/best_controller.yaml)."""
    import optuna

    config = campaign.config.tune
    if config is None:
        raise ConfigError("campaign.tune", "required for pam-campaign tune")
    runs = trial_runs(campaign, config)
    total = trials or config.trials
    parallel = min(config.parallel or engine.workers, total)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        direction="minimize", sampler=optuna.samplers.TPESampler(seed=config.seed, constant_liar=True)
    )
    batches = _TrialBatches(study, engine, runs, campaign.rig_parameters[config.rig], config)
    table = TableWriter(out / "results.csv")
    for _ in range(parallel):
        batches.launch()
    try:
        for future in batches.completed:
            value = batches.take(future, table)
            if value is None:
                continue
            if progress:
                best = min((v for v in batches.values.values() if math.isfinite(v)), default=math.nan)
                sys.stderr.write(f"tune: trial {len(batches.values)}/{total} objective {value:.5g}  best {best:.5g}\n")
            if len(batches.asked) < total:
                batches.launch()
    finally:
        table.close()
    values = batches.values
    _write_trials(out / "trials.csv", config, values, batches.asked)
    plot_history(
        [values[n] for n in sorted(values)],
        out / "history.png",
        f"{campaign.config.name}: tuning {config.rig}/{config.controller} (simulation)",
    )
    if not any(math.isfinite(v) for v in values.values()):
        raise ConfigError("campaign.tune", "no trial gave a finite objective (every run failed)")
    block = best_block(campaign, config, study.best_params, study.best_value, len(values))
    (out / "best_controller.yaml").write_text(block)
    return block


class _TrialBatches:
    """The study's trials on the engine: each asked trial's runs submitted as futures, its rows
    gathered as they finish, its objective told to the study once its last run is in."""

    def __init__(self, study: Any, engine: Any, runs: list[RunSpec], params: Any, config: Tune) -> None:
        self.study = study
        self.engine = engine
        self.runs = runs
        self.params = params
        self.config = config
        self.owner: dict[Any, int] = {}  # future -> trial number
        self.asked: dict[int, tuple[Any, dict[str, float]]] = {}  # trial number -> (trial, gains)
        self.rows: dict[int, list[dict[str, Any]]] = defaultdict(list)
        self.values: dict[int, float] = {}  # trial number -> objective, once told
        self.completed = engine.as_completed([])

    def launch(self) -> None:
        """Ask the next trial and submit its runs with its gains."""
        trial = self.study.ask()
        gains = {k: trial.suggest_float(k, g.low, g.high, log=g.log) for k, g in self.config.gains.items()}
        self.asked[trial.number] = (trial, gains)
        for run in self.runs:
            future = self.engine.submit(
                execute, with_gains(run, trial.number, self.config.controller, gains), self.params
            )
            self.owner[future] = trial.number
            self.completed.add(future)

    def take(self, future: Any, table: TableWriter) -> float | None:
        """A finished run's row into `table` and its trial; the trial's objective once that was its last run."""
        number = self.owner.pop(future)
        row = future.result()
        table.append(row)
        self.rows[number].append(row)
        if len(self.rows[number]) < len(self.runs):
            return None
        import optuna

        trial, _ = self.asked[number]
        value = self.values[number] = objective_value(self.rows[number], self.config.objective)
        if math.isfinite(value):
            self.study.tell(trial, value)
        else:
            self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return value


def _write_trials(
    path: Path, config: Tune, values: dict[int, float], asked: dict[int, tuple[Any, dict[str, float]]]
) -> None:
    """trials.csv: one row per told trial, its gains and objective (repr: exact floats)."""
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["trial", *config.gains, "objective"])
        for number in sorted(values):
            writer.writerow([number, *(repr(asked[number][1][k]) for k in config.gains), repr(values[number])])
