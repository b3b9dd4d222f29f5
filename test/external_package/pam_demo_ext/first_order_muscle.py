"""One muscle as two first-order lags: regulator P' = (u - P) / tau_p, contraction y' = (g P - y) / tau.

| symbol | here |
|---|---|
| g, static contraction per gauge pressure | `gain_m_per_pa` |
| tau, the muscle's lag | `time_constant_s` |
| tau_p, the proportional regulator's lag | `regulator_time_constant_s` |
| F = k P, the force a load cell reads | `force_n_per_pa` |

State vector: [y contraction m, P chamber gauge Pa]; each fine step is exact for its held inputs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import param
from pam_sim.models import plant_model
from pam_sim.models.common import model_params, regulator_lag


@dataclass(frozen=True, kw_only=True)
class FirstOrderMuscleParams:
    """The `plant.params` block of `model: first_order_muscle`."""

    gain_m_per_pa: float = param("m per Pa; static contraction per chamber gauge pressure", gt=0.0)
    time_constant_s: float = param("s; the contraction's first-order lag", gt=0.0)
    regulator_time_constant_s: float = param("s; the pressure regulator's first-order lag", gt=0.0)
    force_n_per_pa: float = param("N per Pa; the effort channel", default=0.0, ge=0.0)


class FirstOrderMuscle:
    outputs = ("contraction",)
    chambers = ("muscle",)

    def __init__(self, params: FirstOrderMuscleParams) -> None:
        self._params = params

    @property
    def params(self) -> FirstOrderMuscleParams:
        return self._params

    def initial_state(self) -> np.ndarray:
        return np.zeros(2)

    def step(self, state: np.ndarray, command_pa: np.ndarray, dt: float) -> np.ndarray:
        p = self._params
        y, pressure = float(state[0]), float(state[1])
        target = p.gain_m_per_pa * pressure
        y = target + (y - target) * math.exp(-dt / p.time_constant_s)
        return np.array([y, regulator_lag(pressure, float(command_pa[0]), dt, p.regulator_time_constant_s)])

    def measured_outputs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self._params
        y, pressure = float(state[0]), float(state[1])
        velocity = (p.gain_m_per_pa * pressure - y) / p.time_constant_s
        return np.array([y]), np.array([velocity]), np.array([p.force_n_per_pa * pressure])

    def chamber_pressures(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[1]])


@plant_model("first_order_muscle")
def build(plant_section: Mapping[str, Any]) -> FirstOrderMuscle:
    return FirstOrderMuscle(model_params(FirstOrderMuscleParams, plant_section))
