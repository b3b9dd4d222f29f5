"""Plant model protocol and the registry that finds models by name (entry points).

A model is a plain object: it owns its parameters, integrates one fine step, and
reports true outputs and chamber pressures. Adding a rig = one module + one YAML +
one `pam_rigs.plant_models` entry point.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from importlib.metadata import entry_points
from typing import Any, Protocol

import numpy as np

from pam_control.compiled import kernel_choice
from pam_interfaces.config import ConfigError

ENTRY_POINT_GROUP = "pam_rigs.plant_models"


class PlantModel(Protocol):
    """Continuous dynamics of one rig, stepped by a fixed fine step."""

    outputs: tuple[str, ...]
    chambers: tuple[str, ...]

    @property
    def params(self) -> object:
        """The model's frozen parameter dataclass, the `plant.params` schema (pam-identify fits it)."""
        ...

    def initial_state(self) -> np.ndarray:
        """State vector at the start of a run (the rig at rest)."""
        ...

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        """State after `dt` s with the regulator commands `command_pa` held constant."""
        ...

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True (position, velocity, effort) of the output channels, SI."""
        ...

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        """True chamber gauge pressures, Pa."""
        ...

    # Optional: `advance(state, command_pa, dt, steps)` doing `steps` fine steps at once
    # (a model's own hot loop), and `measured_floats(state)` giving (positions, velocities,
    # efforts, chamber pressures) as lists of floats, the values of `measured_outputs` and
    # `chamber_pressures` without their arrays; `pam_sim.plant.Plant` uses them when present
    # (`test/pam_sim/test_model_advance.py` checks both against the reference forms, bit for bit).
    # Optional: `output_range()`, per output channel the (low, high) SI range where the model holds
    # (e.g. a muscle's contraction below its largest); `Plant.check_rig` keeps `rig.limits` inside it.


class ModelFactory(Protocol):
    def __call__(self, plant_section: Mapping[str, Any]) -> PlantModel: ...


@functools.cache  # scanning the installed distributions costs 40-300 ms; once per process
def available_models() -> dict[str, ModelFactory]:
    """Model name -> factory, from the installed entry points."""
    return {ep.name: ep.load() for ep in entry_points(group=ENTRY_POINT_GROUP)}


def build_model(plant_section: Mapping[str, Any] | None) -> PlantModel:
    """The model named by `plant.model`, built and validated from the `plant` section."""
    if not isinstance(plant_section, Mapping):
        raise ConfigError("plant", "required section is missing")
    kernel_choice()  # a misspelt PAM_KERNEL fails on every rig, not only on those with a kernel
    name = plant_section.get("model")
    models = available_models()
    if name not in models:
        raise ConfigError("plant.model", f"unknown model {name!r} (known: {', '.join(sorted(models))})")
    return models[name](plant_section)
