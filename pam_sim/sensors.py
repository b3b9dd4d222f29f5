"""Sensor models: seeded Gaussian noise, quantisation to a resolution, optional delay; the velocity estimate.

`VelocityFilter` is the one velocity estimate of the rigs: the simulated plant (`plant.sensors.
velocity_filter_s`) and the DAQ bridge both differentiate measured positions through it.
"""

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
        # read once: measure() runs per channel per tick
        self._noise_std, self._resolution, self._delay = config.noise_std, config.resolution, config.delay_periods
        if self._noise_std == 0.0 and self._resolution == 0.0 and self._delay == 0:
            self.measure = _ideal  # type: ignore[method-assign]  # per-instance fast path, same signature

    def measure(self, true_value: float) -> float:
        value = true_value
        if self._noise_std > 0.0:
            value += float(self._rng.normal(0.0, self._noise_std))
        if self._resolution > 0.0:
            value = round(value / self._resolution) * self._resolution
        if self._delay == 0:
            return value
        self._queue.append(value)
        if len(self._queue) <= self._delay:
            return self._queue[0]
        return self._queue.popleft()


def _ideal(true_value: float) -> float:
    """An ideal channel: no noise, no quantisation, no delay."""
    return true_value


class VelocityFilter:
    """Velocity from positions sampled every period: backward difference, then a first-order low-pass.

        v_raw(k) = (y(k) - y(k-1)) / T,   v(k) = v(k-1) + alpha (v_raw(k) - v(k-1)),   alpha = T / (tau + T)

    (the backward-Euler discretisation of tau v' + v = v_raw); tau = 0 gives alpha = 1, the raw
    difference. The first sample has no predecessor: its estimate is zero. Pure, one per rig.
    """

    def __init__(self, channels: int, period_s: float, time_constant_s: float) -> None:
        if not period_s > 0.0 or not time_constant_s >= 0.0:
            raise ValueError(
                f"velocity filter needs period_s > 0 and time_constant_s >= 0, got {period_s}, {time_constant_s}"
            )
        self.period_s = period_s
        self.alpha = period_s / (time_constant_s + period_s) if time_constant_s > 0.0 else 1.0
        self._estimate = np.zeros(channels)
        self._previous: np.ndarray | None = None

    def update(self, position: np.ndarray) -> np.ndarray:
        """The velocity estimate [SI unit of the position per s] after this sample (a copy)."""
        position = np.array(position, dtype=float)
        if self._previous is not None:
            raw = (position - self._previous) / self.period_s
            self._estimate = self._estimate + self.alpha * (raw - self._estimate)
        self._previous = position
        return self._estimate.copy()
