"""The signals that cross the graph, as plain arrays: what a law sees and what it returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Measurement:
    """One tick of the plant: outputs (SI) and chamber gauge pressures (Pa)."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    pressure_pa: np.ndarray


@dataclass
class Reference:
    """Desired outputs and their first two time derivatives at one tick."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
