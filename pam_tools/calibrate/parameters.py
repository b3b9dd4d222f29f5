"""The parameters a fit moves: dotted names under `plant.params`, their values and schema bounds.

A name is `plant.params.<field>`, `plant.params.<block>.<field>` (a nested schema, e.g. the
dual-PAM arm's `muscle_upper.f1`) or `plant.params.<table>[i]` (one entry of a table). A bare
table name stands for all its entries. Bounds come from the model's schema (`param(ge=, gt=,
le=, lt=)`); a strict bound (gt, lt) is moved inwards by a relative 1e-9 so that scipy's
trust-region solver, which needs strictly feasible points, can start on it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pam_interfaces.config import ConfigError

PREFIX = "plant.params."
_INDEXED = re.compile(r"^(?P<path>[A-Za-z0-9_.]+)\[(?P<index>\d+)\]$")


@dataclass(frozen=True)
class FitParameter:
    """One scalar the fit moves: its dotted name, path in `plant.params`, table index, bounds."""

    name: str
    path: tuple[str, ...]
    index: int | None
    lower: float
    upper: float

    def get(self, params: Mapping[str, Any]) -> float:
        node: Any = params
        for part in self.path:
            node = node[part]
        return float(node[self.index] if self.index is not None else node)

    def set(self, params: dict[str, Any], value: float) -> None:
        node: Any = params
        for part in self.path[:-1]:
            node = node[part]
        leaf = self.path[-1]
        if self.index is None:
            node[leaf] = float(value)
        else:
            table = list(node[leaf])
            table[self.index] = float(value)
            node[leaf] = table


def _bounds(meta: Mapping[str, Any]) -> tuple[float, float]:
    lower, upper = -math.inf, math.inf
    if meta.get("ge") is not None:
        lower = float(meta["ge"])
    if meta.get("gt") is not None:
        lower = float(meta["gt"]) + 1e-9 * max(abs(float(meta["gt"])), 1e-12)
    if meta.get("le") is not None:
        upper = float(meta["le"])
    if meta.get("lt") is not None:
        upper = float(meta["lt"]) - 1e-9 * max(abs(float(meta["lt"])), 1e-12)
    return lower, upper


def _field(schema: type, name: str, where: str) -> tuple[Any, dataclasses.Field]:
    fields = {f.name: f for f in dataclasses.fields(schema)}
    if name not in fields:
        raise ConfigError(where, f"is not a parameter of this model (known: {', '.join(fields)})")
    return typing.get_type_hints(schema)[name], fields[name]


def resolve(names: list[str], schema: type, params: Mapping[str, Any]) -> list[FitParameter]:
    """FitParameters of `names` against the model's parameter schema and the rig's `plant.params`."""
    resolved = [p for raw in names for p in _resolve_one(raw.strip(), schema, params)]
    seen = set()
    for p in resolved:
        if p.name in seen:
            raise ConfigError(p.name, "is named twice in --params")
        seen.add(p.name)
    return resolved


def _resolve_one(name: str, schema: type, params: Mapping[str, Any]) -> list[FitParameter]:
    """The FitParameters one --params name stands for (a table's every entry for a bare table name)."""
    if not name.startswith(PREFIX):
        raise ConfigError(name, f"--params names parameters under {PREFIX}, e.g. {PREFIX}mass_kg")
    match = _INDEXED.match(name[len(PREFIX) :])
    dotted, index = (match["path"], int(match["index"])) if match else (name[len(PREFIX) :], None)
    path = tuple(dotted.split("."))
    hint, field = _schema_field(schema, name, path)
    lower, upper = _bounds(field.metadata)
    value = _rig_value(params, name, path)
    if dataclasses.is_dataclass(hint):
        raise ConfigError(name, "is a block; name its fields")
    if typing.get_origin(hint) is tuple:
        indices = range(len(value)) if index is None else [index]
        if index is not None and index >= len(value):
            raise ConfigError(name, f"index {index} is past the table's {len(value)} entries")
        base = PREFIX + ".".join(path)
        return [FitParameter(f"{base}[{i}]", path, i, lower, upper) for i in indices]
    if index is not None:
        raise ConfigError(name, "is a scalar, not a table")
    if typing.get_origin(hint) is not None or hint not in (float, int):
        raise ConfigError(name, f"is not a number ({hint})")
    if hint is int:
        raise ConfigError(name, "is an integer; the fit moves real-valued parameters only")
    return [FitParameter(name, path, None, lower, upper)]


def _schema_field(schema: type, name: str, path: tuple[str, ...]) -> tuple[Any, dataclasses.Field]:
    """(type hint, field) of `path` in the schema, through nested blocks."""
    node_schema = schema
    for depth, part in enumerate(path):
        hint, field = _field(node_schema, part, PREFIX + ".".join(path[: depth + 1]))
        if depth < len(path) - 1:
            if not dataclasses.is_dataclass(hint):
                raise ConfigError(name, f"{part} is a value, not a block")
            node_schema = typing.cast(type, hint)  # a field's hint is a class, not an instance
    return hint, field


def _rig_value(params: Mapping[str, Any], name: str, path: tuple[str, ...]) -> Any:
    """The rig file's value at `path` in `plant.params`; ConfigError if the rig file does not set it."""
    value: Any = params
    for part in path:
        if not isinstance(value, Mapping) or part not in value:
            raise ConfigError(name, "is not set in the rig file (fit only what the rig file holds)")
        value = value[part]
    return value


def with_values(plant_section: Mapping[str, Any], fit: list[FitParameter], values: list[float]) -> dict[str, Any]:
    """A deep copy of the `plant` section with the fitted parameters set to `values`."""
    section = copy.deepcopy(dict(plant_section))
    for parameter, value in zip(fit, values, strict=True):
        parameter.set(section["params"], value)
    return section


def overlay(fit: list[FitParameter], values: list[float], plant_params: Mapping[str, Any]) -> dict[str, Any]:
    """The `plant.params` entries the fit changed, whole tables where an entry changed (nested mapping)."""
    changed: dict[str, Any] = {}
    fitted = copy.deepcopy(dict(plant_params))
    for parameter, value in zip(fit, values, strict=True):
        parameter.set(fitted, value)
    for parameter in fit:
        source: Any = fitted
        target = changed
        for part in parameter.path[:-1]:
            source = source[part]
            target = target.setdefault(part, {})
        leaf = parameter.path[-1]
        target[leaf] = list(source[leaf]) if parameter.index is not None else float(source[leaf])
    return changed
