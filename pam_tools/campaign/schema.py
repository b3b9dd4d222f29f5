"""The campaign file: which rigs, laws, scenarios and perturbed plants to run, validated.

A campaign YAML has one top-level `campaign` mapping (this schema). It is not a ROS
parameter file, but it is checked with the same `load_section` machinery: a bad file
fails with one line naming the dotted key. Rig files are named relative to the
campaign file (or as absolute paths).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pam_interfaces.config import ConfigError, load_section, load_yaml_text, param, read_parameter_text
from pam_interfaces.rig import read_rig_file

MODES = ("relative", "scale", "absolute", "set")
DISTRIBUTIONS = ("none", "uniform", "normal")
STATISTICS = ("median", "p95", "max", "mean")


@dataclass(frozen=True, kw_only=True)
class Perturbation:
    """How the rig values matched by one dotted key (wildcards `*`, `**`) change per run.

    A grid (`values`) gives one run per value; a distribution draws `samples` seeded values.
    """

    mode: str = param("relative: v (1 + x); scale: v x; absolute: v + x; set: x", choices=MODES)
    values: tuple[float, ...] = param("grid of x: one run per value", default=())
    distribution: str = param("Monte-Carlo draw of x per run", default="none", choices=DISTRIBUTIONS)
    low: float = param("uniform: lowest x", default=0.0)
    high: float = param("uniform: highest x", default=0.0)
    mean: float = param("normal: mean of x", default=0.0)
    std: float = param("normal: standard deviation of x", default=0.0, ge=0.0)
    one_at_a_time: bool = param(
        "grid: each matched key perturbed alone (one run per key and value), else all together", default=False
    )
    independent: bool = param("distribution: one draw per matched key, else one draw shared by all", default=True)
    unit: str = param(
        "'' = the key's own unit; 's' = x in seconds, turned into whole control periods "
        "of the rig (rounded up; e.g. a sensor delay)",
        default="",
        choices=("", "s"),
    )
    base: float | None = param(
        "value perturbed when the rig file lacks the key (else the key must exist)", default=None
    )
    exclude: tuple[str, ...] = param(
        "keys left alone: dotted (wildcards allowed), or a bare name (e.g. *table*) for the last part", default=()
    )

    def validate(self, prefix: str) -> None:
        if bool(self.values) == (self.distribution != "none"):
            raise ConfigError(f"{prefix}.values", "give either a grid `values` or a `distribution`, not both")
        if self.one_at_a_time and not self.values:
            raise ConfigError(f"{prefix}.one_at_a_time", "applies to a grid (`values`) only")
        if self.distribution == "uniform" and not self.low < self.high:
            raise ConfigError(f"{prefix}.high", f"must be > low ({self.low}) for a uniform draw")
        if self.distribution == "normal" and self.std <= 0.0:
            raise ConfigError(f"{prefix}.std", "must be > 0 for a normal draw")


@dataclass(frozen=True, kw_only=True)
class Case:
    """One named plant condition: a set of perturbations (none = the rig as it is)."""

    description: str = param("one line shown in the summary", default="")
    perturb: dict[str, Perturbation] = param("dotted key (wildcards) -> perturbation", default={})
    samples: int = param("Monte-Carlo draws, for perturbations with a distribution", default=1, ge=1)
    rigs: tuple[str, ...] = param("only these rigs (names under campaign.rigs); empty = all", default=())


@dataclass(frozen=True, kw_only=True)
class RigEntry:
    """A rig of the campaign and what runs on it."""

    file: str = param("rig YAML, relative to the campaign file")
    controllers: tuple[str, ...] = param("controller blocks (empty = rig.defaults.controller)", default=())
    scenarios: tuple[str, ...] = param("scenario blocks (empty = rig.defaults.scenario)", default=())
    duration_s: float | None = param(
        "s simulated per run (default: campaign.duration_s, then the rig's)", default=None, gt=0.0
    )


@dataclass(frozen=True, kw_only=True)
class GainRange:
    """A tuned gain: dotted key inside the controller block, and its search range."""

    low: float = param("lowest value tried")
    high: float = param("highest value tried")
    log: bool = param("search on a log scale (positive bounds)", default=False)

    def validate(self, prefix: str) -> None:
        if not self.low < self.high:
            raise ConfigError(f"{prefix}.high", f"must be > low ({self.low})")
        if self.log and self.low <= 0.0:
            raise ConfigError(f"{prefix}.low", "must be > 0 on a log scale")


@dataclass(frozen=True, kw_only=True)
class Objective:
    """What a tuning trial minimises over the runs of its gains."""

    metric: str = param("metric column of the results table", default="rmse")
    statistic: str = param("over the trial's runs", default="p95", choices=STATISTICS)
    violation_penalty: float = param("metric units added per constraint violation (mean per run)", default=0.0, ge=0.0)
    failure_penalty: float = param(
        "metric units added per failed or unstable run (fraction x this)", default=1.0, ge=0.0
    )


@dataclass(frozen=True, kw_only=True)
class Tune:
    """`pam-campaign tune`: an optuna study over named gains of one controller block."""

    rig: str = param("rig (name under campaign.rigs) whose controller is tuned")
    controller: str = param("controller block tuned; its runs are the campaign's scenarios x cases on that rig")
    gains: dict[str, GainRange] = param("dotted key inside the block -> range")
    trials: int = param("trials of the study", default=20, ge=1)
    parallel: int = param("trials evaluated at once (0 = one per worker)", default=0, ge=0)
    seed: int = param("seed of the sampler (TPE)", default=0, ge=0)
    objective: Objective = param("what is minimised", default=Objective())

    def validate(self, prefix: str) -> None:
        if not self.gains:
            raise ConfigError(f"{prefix}.gains", "needs at least one gain")


@dataclass(frozen=True, kw_only=True)
class CampaignConfig:
    """The `campaign` mapping."""

    name: str = param("campaign name (directories, titles)")
    description: str = param("one line", default="")
    rigs: dict[str, RigEntry] = param("rig name -> its file and what runs on it")
    cases: dict[str, Case] = param("plant conditions (default: the rig as it is)", default={})
    duration_s: float | None = param("s simulated per run (default: each rig's)", default=None, gt=0.0)
    seed: int = param("seed of every Monte-Carlo draw", default=0, ge=0)
    noise_seeds: tuple[int, ...] = param("plant.seed of each repetition (empty = the rig's own)", default=())
    tune: Tune | None = param("gain search (pam-campaign tune)", default=None)

    def validate(self, prefix: str) -> None:
        if not self.rigs:
            raise ConfigError(f"{prefix}.rigs", "needs at least one rig")
        for name, case in self.cases.items():
            for rig in case.rigs:
                if rig not in self.rigs:
                    raise ConfigError(f"{prefix}.cases.{name}.rigs", f"unknown rig {rig!r}")
        if self.tune is not None and self.tune.rig not in self.rigs:
            raise ConfigError(
                f"{prefix}.tune.rig", f"unknown rig {self.tune.rig!r} (campaign has: {', '.join(self.rigs)})"
            )


@dataclass
class Campaign:
    """A validated campaign with its rig files read."""

    config: CampaignConfig
    path: Path
    rig_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    rig_files: dict[str, str] = field(default_factory=dict)  # as written in the campaign file

    @property
    def cases(self) -> dict[str, Case]:
        return dict(self.config.cases) or {"nominal": Case()}


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file and the rig files it names (ConfigError names the key)."""
    path = Path(path)
    document = load_yaml_text(read_parameter_text(path, "campaign file"), str(path))
    if not isinstance(document, Mapping) or set(document) != {"campaign"}:
        raise ConfigError("campaign", f"{path} must hold exactly one top-level `campaign` mapping")
    config = load_section(CampaignConfig, document["campaign"], "campaign")
    campaign = Campaign(config, path)
    for name, entry in config.rigs.items():
        rig_path = Path(entry.file) if Path(entry.file).is_absolute() else path.parent / entry.file
        if not rig_path.exists():
            raise ConfigError(f"campaign.rigs.{name}.file", f"no such rig file {rig_path}")
        params = read_rig_file(rig_path)
        for section, names in (("controllers", entry.controllers), ("scenarios", entry.scenarios)):
            for block in names:
                if block not in params.get(section, {}):
                    raise ConfigError(
                        f"campaign.rigs.{name}.{section}",
                        f"{block!r} is not in {rig_path.name} (it has: {', '.join(sorted(params.get(section, {})))})",
                    )
        campaign.rig_parameters[name] = params
        campaign.rig_files[name] = entry.file
    if config.tune is not None:
        tune, params = config.tune, campaign.rig_parameters[config.tune.rig]
        if tune.controller not in params.get("controllers", {}):
            raise ConfigError(
                "campaign.tune.controller", f"{tune.controller!r} is not a controller of rig {tune.rig!r}"
            )
    return campaign
