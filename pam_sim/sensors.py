"""Sensor models: seeded Gaussian noise, quantisation to a resolution, optional delay."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from pam_interfaces.config import param


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """One measured channel; every effect can be switched off with 0."""

    resolution: float = param("SI unit of the channel; quantisation step, 0 = none", default=0.0, ge=0.0)
    noise_std: float = param("SI unit of the channel; Gaussian noise standard deviation", default=0.0, ge=0.0)
    delay_periods: int = param("control periods of transport delay", default=0, ge=0)


class Sensor:
    """Applies noise, then quantisation, then delay, to one channel per call."""

    def __init__(self, config: SensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._queue: deque[float] = deque()

    def measure(self, true_value: float) -> float:
        value = true_value
        if self.config.noise_std > 0.0:
            value += float(self._rng.normal(0.0, self.config.noise_std))
        if self.config.resolution > 0.0:
            value = round(value / self.config.resolution) * self.config.resolution
        if self.config.delay_periods == 0:
            return value
        self._queue.append(value)
        if len(self._queue) <= self.config.delay_periods:
            return self._queue[0]
        return self._queue.popleft()
