"""Campaign -> runs: rigs x controllers x scenarios x cases (grid or seeded draws) x noise seeds.

Every run is a `RunSpec`: rig, controller, scenario, duration and the concrete overrides
(dotted key -> value) already drawn, so a run is a pure function of its row and the
rig file. Draws use `numpy.random.default_rng` seeded by (campaign seed, rig, case,
sample), so the same campaign file always expands to the same rows.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import zlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pam_control.laws import allow_model_mismatch
from pam_interfaces.config import ConfigError, flatten
from pam_tools.campaign.schema import Campaign, Case, Perturbation
from pam_tools.run.plan import apply_overrides


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: everything needed to reproduce it."""

    run_id: str
    rig: str
    rig_file: str
    controller: str
    scenario: str
    duration_s: float
    case: str
    sample: int
    noise_seed: int | None  # plant.seed (None = the rig's own)
    overrides: dict[str, Any]  # dotted rig key -> value
    factors: dict[str, float]  # dotted rig key -> the drawn/grid x of its perturbation
    new_keys: tuple[str, ...] = ()  # overridden keys the rig file lacks: perturbations with a `base`

    def digest(self) -> str:
        """Hash of everything that defines the run (resume checks it; `new_keys` follows from the
        overrides and the rig file, as the rig file's values are not in it either)."""
        fields = asdict(self)
        del fields["new_keys"]
        text = json.dumps(fields, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _pattern(key: str) -> re.Pattern[str]:
    """Dotted key with `*` (one level) and `**` (any levels) -> regex."""
    parts = []
    for piece in key.split("."):
        if piece == "**":
            parts.append(r"(?:[^.]+\.)*[^.]+")
        else:
            parts.append(re.escape(piece).replace(r"\*", r"[^.]*"))
    return re.compile(r"\.".join(parts) + r"\Z")


def _numeric(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    return isinstance(value, list) and bool(value) and all(_numeric(v) and not isinstance(v, list) for v in value)


def matched_keys(params: Mapping[str, Any], key: str, spec: Perturbation, where: str) -> list[str]:
    """Numeric leaves of the rig matched by `key` (sorted), minus `spec.exclude`."""
    flat = flatten(params)
    if "*" not in key:
        if key not in flat and spec.base is None:
            raise ConfigError(where, f"{key} is not a value of this rig (give `base` to add it)")
        if key in flat and not _numeric(flat[key]):
            raise ConfigError(where, f"{key} is not numeric")
        return [key]
    pattern = _pattern(key)
    excluded = [(_pattern(e), "." in e) for e in spec.exclude]

    def left_alone(k: str) -> bool:  # a pattern without a dot names the key's last part
        return any(e.match(k if dotted else k.rpartition(".")[2]) for e, dotted in excluded)

    found = sorted(k for k, v in flat.items() if pattern.match(k) and _numeric(v) and not left_alone(k))
    if not found:
        raise ConfigError(where, f"{key} matches no numeric value of this rig")
    return found


def perturbed_value(base: Any, x: float, spec: Perturbation, rate_hz: float) -> Any:
    """The new value of one key (lists element-wise with the same x; integers stay integers)."""
    if isinstance(base, list):
        return [perturbed_value(b, x, spec, rate_hz) for b in base]
    if spec.unit == "s":  # whole control periods, rounded up: at least the delay asked for
        x = math.ceil(x * rate_hz - 1e-9)
    value = {
        "relative": lambda: base * (1.0 + x),
        "scale": lambda: base * x,
        "absolute": lambda: base + x,
        "set": lambda: x,
    }[spec.mode]()
    return round(value) if isinstance(base, int) and not isinstance(base, bool) else float(value)


def _draw(spec: Perturbation, rng: np.random.Generator) -> float:
    if spec.distribution == "uniform":
        return float(rng.uniform(spec.low, spec.high))
    return float(rng.normal(spec.mean, spec.std))


def case_variants(
    campaign: Campaign, rig: str, case_name: str, case: Case
) -> tuple[list[dict[str, float]], dict[str, Perturbation]]:
    """(dotted key -> x) of every run of one case on one rig, and the perturbation of each key: the grid's
    product, once per seeded sample of the drawn keys."""
    specs, grids, draws = _case_keys(campaign.rig_parameters[rig], case_name, case)
    variants: list[dict[str, float]] = []
    samples = case.samples if draws else 1
    for sample in range(samples):
        rng = np.random.default_rng(
            [campaign.config.seed, zlib.crc32(rig.encode()), zlib.crc32(case_name.encode()), sample]
        )
        drawn = [_drawn(spec, keys, rng) for spec, keys in draws]
        for combo in itertools.product(*grids) if grids else [()]:
            factors: dict[str, float] = {}
            for part in (*combo, *drawn):
                factors.update(part)
            variants.append(factors)
    return variants, specs


def _case_keys(
    params: Mapping[str, Any], case_name: str, case: Case
) -> tuple[dict[str, Perturbation], list[list[dict[str, float]]], list[tuple[Perturbation, list[str]]]]:
    """The case's perturbed keys: (the perturbation of each key, the grid's axes (a product of them is
    one run), the drawn perturbations with their keys). A key perturbed twice is refused."""
    specs: dict[str, Perturbation] = {}
    grids: list[list[dict[str, float]]] = []
    draws: list[tuple[Perturbation, list[str]]] = []
    for key, spec in case.perturb.items():
        keys = matched_keys(params, key, spec, f"campaign.cases.{case_name}.perturb.{key}")
        for k in keys:
            if k in specs:
                raise ConfigError(f"campaign.cases.{case_name}.perturb.{key}", f"{k} is already perturbed")
            specs[k] = spec
        if not spec.values:
            draws.append((spec, keys))
        elif spec.one_at_a_time:
            grids.append([{k: x} for k in keys for x in spec.values])
        else:
            grids.append([dict.fromkeys(keys, x) for x in spec.values])
    return specs, grids, draws


def _drawn(spec: Perturbation, keys: list[str], rng: np.random.Generator) -> dict[str, float]:
    """One sample's x of `keys`: one draw per key (`independent`), else one shared."""
    if spec.independent:
        return {k: _draw(spec, rng) for k in keys}
    return dict.fromkeys(keys, _draw(spec, rng))


def expand(campaign: Campaign) -> list[RunSpec]:
    """Every run of the campaign, in a fixed order."""
    runs: list[RunSpec] = []
    config = campaign.config
    seeds: tuple[int | None, ...] = config.noise_seeds or (None,)
    for rig, entry in config.rigs.items():
        params = campaign.rig_parameters[rig]
        defaults = params["rig"]["defaults"]
        rate_hz = float(params["rig"]["timing"]["control_rate_hz"])
        flat = flatten(params)
        duration = entry.duration_s or config.duration_s or float(defaults["duration_s"])
        for case_name, case in campaign.cases.items():
            if case.rigs and rig not in case.rigs:
                continue
            variants, specs = case_variants(campaign, rig, case_name, case)
            for sample, factors in enumerate(variants):
                overrides = {
                    key: perturbed_value(flat.get(key, specs[key].base), x, specs[key], rate_hz)
                    for key, x in factors.items()
                }
                new_keys = tuple(key for key in overrides if key not in flat)  # matched_keys: each has a base
                for controller in entry.controllers or (defaults["controller"],):
                    for scenario in entry.scenarios or (defaults["scenario"],):
                        for seed in seeds:
                            tag = "" if seed is None else f"/n{seed}"
                            runs.append(
                                RunSpec(
                                    f"{rig}/{controller}/{scenario}/{case_name}/{sample}{tag}",
                                    rig,
                                    campaign.rig_files[rig],
                                    controller,
                                    scenario,
                                    float(duration),
                                    case_name,
                                    sample,
                                    seed,
                                    overrides,
                                    factors,
                                    new_keys,
                                )
                            )
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise ConfigError("campaign.rigs", "two runs share an id (a controller or scenario listed twice?)")
    return runs


def run_parameters(params: Mapping[str, Any], run: RunSpec) -> dict[str, Any]:
    """The rig parameters of `run` (a copy): its overrides and noise seed set by `pam_tools.run.plan`'s
    `apply_overrides` (every key the rig's, but those the campaign gave a `base` and `plant.seed`); with
    plant.params overridden, the laws that check their muscle against the plant's are told the mismatch
    is meant."""
    values = dict(run.overrides)
    if run.noise_seed is not None:
        values["plant.seed"] = run.noise_seed
    result = apply_overrides(params, values, new_keys={*run.new_keys, "plant.seed"})
    if any(key.startswith("plant.params.") for key in values):
        allow_model_mismatch(result)  # the laws keep the rig file's design: tested on a plant they were not
    return result
