"""Sensor models: seeded Gaussian noise, quantisation to a resolution, optional delay; the velocity estimate.

`VelocityFilter` is the one velocity estimate of the rigs: the simulated plant (`plant.sensors.
velocity_filter_s`) and the DAQ bridge both differentiate measured positions through it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pam_interfaces.config import param


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """One measured channel; every effect can be switched off with 0."""

    resolution: float = param("SI unit of the channel; quantisation step, 0 = none", default=0.0, ge=0.0)
    noise_std: float = param("SI unit of the channel; Gaussian noise standard deviation", default=0.0, ge=0.0)
    delay_periods: int = param("control periods of transport delay", default=0, ge=0)


class NormalStream:
    """Standard normal draws of one generator, drawn a block at a time, handed out one by one.

    Why: `Generator.normal(0, s)` per channel per tick costs about 1 us of call overhead; a block
    of `standard_normal` gives the same numbers in the same order (numpy's `normal(loc, scale)` is
    `loc + scale * standard_normal()`, element by element, no caching between calls), so the
    sensors that share one stream draw exactly what they drew from the generator one call at a
    time (`test/pam_sim/test_normal_stream.py`). Only the generator's state after the run differs (it
    is ahead by the unused part of the block): nothing else may draw from it.
    """

    BLOCK = 1024

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._block: list[float] = []
        self._next = 0

    def __call__(self) -> float:
        """The next standard normal draw."""
        if self._next == len(self._block):
            self._block = self._rng.standard_normal(self.BLOCK).tolist()
            self._next = 0
        value = self._block[self._next]
        self._next += 1
        return value

    def take(self, count: int) -> np.ndarray:
        """The next `count` draws as one array: what `count` calls would return (the compiled in-process
        loop, `pam_loop.fastloop`, gets its sensor noise so). The rest of the current block first, then
        whole blocks drawn in one `standard_normal` call (the numbers of as many block-sized calls, as
        `test_the_stream_hands_out_each_draw_once` shows), the last one's unused part kept for later
        calls; 8 bytes per draw, no Python float each."""
        head = np.array(self._block[self._next : self._next + count], dtype=float)
        self._next += len(head)
        rest = count - len(head)
        if rest <= 0:
            return head
        blocks = -(-rest // self.BLOCK)
        drawn = self._rng.standard_normal(blocks * self.BLOCK)
        self._block = drawn[(blocks - 1) * self.BLOCK :].tolist()
        self._next = rest - (blocks - 1) * self.BLOCK
        return np.concatenate([head, drawn[:rest]])


class Sensor:
    """Applies noise, then quantisation, then delay, to one channel per call.

    `rng`: a generator (one scalar draw per call) or a `NormalStream` the plant's sensors share
    (the same numbers, faster)."""

    def __init__(self, config: SensorConfig, rng: np.random.Generator | NormalStream) -> None:
        self.config = config
        self._rng = rng
        self._stream = rng if isinstance(rng, NormalStream) else None
        self._queue: deque[float] = deque()
        # read once: measure() runs per channel per tick
        self._noise_std, self._resolution, self._delay = config.noise_std, config.resolution, config.delay_periods
        if self._noise_std == 0.0 and self._resolution == 0.0 and self._delay == 0:
            self.measure = _ideal  # type: ignore[method-assign]  # per-instance fast path, same signature
        elif self._delay == 0 and self._stream is not None:  # the plant's sensors: no delay, a shared stream
            fast = _undelayed(self._noise_std, self._resolution, self._stream)
            self.measure = fast  # type: ignore[method-assign,assignment]  # same signature as measure

    def measure(self, true_value: float) -> float:
        value = true_value
        if self._noise_std > 0.0:
            if self._stream is not None:
                value += 0.0 + self._noise_std * self._stream()  # = Generator.normal(0.0, std), see NormalStream
            else:
                value += float(self._rng.normal(0.0, self._noise_std))  # type: ignore[union-attr]  # a Generator here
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


def _undelayed(noise_std: float, resolution: float, draw: NormalStream) -> Callable[[float], float]:
    """`Sensor.measure` without delay, its branches taken once: the same operations in the same
    order (0.4-0.6 us instead of 0.7-1.2 per channel and tick; test/pam_sim/test_normal_stream.py)."""
    if noise_std > 0.0 and resolution > 0.0:

        def noisy_quantised(true_value: float) -> float:
            return round((true_value + (0.0 + noise_std * draw())) / resolution) * resolution

        return noisy_quantised
    if noise_std > 0.0:

        def noisy(true_value: float) -> float:
            return true_value + (0.0 + noise_std * draw())

        return noisy

    def quantised(true_value: float) -> float:
        return round(true_value / resolution) * resolution

    return quantised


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
        self._channels = channels
        self._estimate = [0.0] * channels
        self._previous: list[float] | None = None

    def update(self, position: np.ndarray | list[float]) -> np.ndarray:
        """The velocity estimate [SI unit of the position per s] after this sample (a copy)."""
        return np.array(self.update_floats(np.asarray(position, dtype=float).tolist()))

    def update_floats(self, position: list[float]) -> list[float]:
        """`update` on a list of floats (the plant's per-tick path): element by element the same
        IEEE operations as the array form, so the same bits; the list returned is the caller's."""
        if len(position) != self._channels:
            raise ValueError(f"velocity filter of {self._channels} channels got {len(position)} positions")
        previous, period, alpha = self._previous, self.period_s, self.alpha
        if previous is not None:
            estimate = self._estimate
            self._estimate = [
                v + alpha * ((y - y0) / period - v) for y, y0, v in zip(position, previous, estimate, strict=True)
            ]
        self._previous = list(position)
        return list(self._estimate)
