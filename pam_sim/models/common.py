"""Pieces several rig models share: the regulator lag and the reading of their YAML block."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeVar

from pam_interfaces.config import load_section

T = TypeVar("T")


def regulator_lag(pressure_pa: float, command_pa: float, dt: float, time_constant_s: float) -> float:
    """Exact step of a first-order lag (a Festo proportional regulator) over dt."""
    return pressure_pa + (command_pa - pressure_pa) * (1.0 - math.exp(-dt / time_constant_s))


def model_params(schema: type[T], plant_section: Mapping[str, Any]) -> T:
    """The validated `plant.params` block of a rig."""
    return load_section(schema, plant_section.get("params"), "plant.params")
