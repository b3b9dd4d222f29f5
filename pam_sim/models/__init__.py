"""Plant model protocol and the registry that finds models by name.

A model is a plain object: it owns its parameters, integrates one fine step, and
reports true outputs and chamber pressures. A rig = one model module here whose build
function is decorated `@plant_model("<model>")`, plus one rig YAML whose `plant.model`
names it; found by reading this folder (no import), only the model a run builds is
imported. A model in another package = the same decorated function there, plus an entry
point `<model> = <module>:<function>` in that package's `pam_rigs.plant_models` group.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, TypeVar

import numpy as np

from pam_control.compiled import kernel_choice
from pam_interfaces import registry_scan
from pam_interfaces.config import ConfigError
from pam_interfaces.registry import Registry, mark

ENTRY_POINT_GROUP = registry_scan.MODEL_KIND.group
MODELS = Registry(registry_scan.MODEL_KIND)

F = TypeVar("F", bound=Callable[..., Any])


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
    # Optional: `pressure_covered()`, (the plant.params key, the highest pressure [Pa] its data cover),
    # e.g. a table's last breakpoint; `Plant.check_rig` keeps `rig.limits.pressure_max_pa` at or below it.


class ModelFactory(Protocol):
    def __call__(self, plant_section: Mapping[str, Any]) -> PlantModel: ...


def plant_model(name: str, summary: str = "") -> Callable[[F], F]:
    """Register the decorated function (a `ModelFactory`) as plant model `name`; `summary` (default:
    the module docstring's first line) is its line in `pam-run --help`. Both are string literals:
    the registry reads them from the source."""
    return mark(name, summary)


def model_summaries() -> dict[str, str]:
    """Model name -> one-line summary of every plant model, in this package and in others."""
    return MODELS.listing()


def load_model(name: str) -> ModelFactory:
    """The factory of plant model `name` (KeyError if there is none); its module imported once."""
    factory: ModelFactory = MODELS.load(name)
    return factory


def build_model(plant_section: Mapping[str, Any] | None) -> PlantModel:
    """The model named by `plant.model`, built and validated from the `plant` section."""
    if not isinstance(plant_section, Mapping):
        raise ConfigError("plant", "required section is missing")
    kernel_choice()  # a misspelt PAM_KERNEL fails on every rig, not only on those with a kernel
    name = plant_section.get("model")
    known = MODELS.names()
    if name not in known:
        raise ConfigError("plant.model", f"unknown model {name!r} (known: {', '.join(known)})")
    return load_model(str(name))(plant_section)
