"""Pieces several rig models share: the regulator lag, the reading of their YAML block, and their
fine-step kernel on the run's path."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from pam_control.compiled import compiled, kernel_path
from pam_interfaces.config import load_section

T = TypeVar("T")


def regulator_lag(pressure_pa: float, command_pa: float, dt: float, time_constant_s: float) -> float:
    """Exact step of a first-order lag (a Festo proportional regulator) over dt."""
    return pressure_pa + (command_pa - pressure_pa) * (1.0 - math.exp(-dt / time_constant_s))


def model_params(schema: type[T], plant_section: Mapping[str, Any]) -> T:
    """The validated `plant.params` block of a rig."""
    return load_section(schema, plant_section.get("params"), "plant.params")


class FineSteps:
    """A model's fine-step kernel (`pam_sim.kernels`) on the run's path: compiled on the numba path, as plain
    Python otherwise, fed Python floats there (numpy scalars would neither raise where Python raises nor
    run as fast). The same bits either way (`test/pam_sim/test_model_advance.py`)."""

    def __init__(
        self, function: Callable[..., np.ndarray], kernel: str | None, constants: Callable[[float], np.ndarray]
    ) -> None:
        """`kernel`: `python` or `numba` (`pam_control.compiled.kernel_path`; None: PAM_KERNEL);
        `constants(dt)`: the kernel's constants array for fine step dt (built once per dt)."""
        self.path = kernel_path(kernel)
        self.compiled = self.path == "numba"
        self.run = compiled(function) if self.compiled else function
        self._constants_of = constants
        self._by_dt: dict[float, Any] = {}

    def data(self, values: Any) -> Any:
        """`values` as the kernel takes them: a float64 array compiled, a list of Python floats as Python."""
        array = np.asarray(values, dtype=float)
        return array if self.compiled else array.tolist()

    def constants(self, dt: float) -> Any:
        """The kernel's constants for fine step `dt`, as `data`."""
        found = self._by_dt.get(dt)
        if found is None:
            found = self._by_dt[dt] = self.data(self._constants_of(dt))
        return found
