"""Reference trajectories from a scenario YAML block: position, velocity, acceleration at t.

Each scenario kind is a schema + a generator in `SCENARIO_KINDS`; adding a kind is one
entry there. Values are in the unit of the rig's main output (m or rad). The other
output channels get zero references.

A switch at time T (a step, a pulse edge, the paper kinds' t1) takes effect after T: a tick
exactly at T still has the value before it. A run of D s has ticks 0..D inclusive, so a run
that ends on a switching time (the single PAM's 10 s steps run for 10 s) ends on the value it
held, not on the first tick of the next step. Every path evaluates the scenario here (the
graph's `reference` node, `pam_loop.inprocess` and its compiled loop), so they agree.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.signals import Reference


@dataclass(frozen=True, kw_only=True)
class Steps:
    """Piecewise-constant: values[i] after times_s[i] (values[0] at 0 as well)."""

    kind: str = param("steps")
    times_s: tuple[float, ...] = param("s; switching times, increasing, the first one 0")
    values: tuple[float, ...] = param("main-output unit; the value from each time on")

    def validate(self, prefix: str) -> None:
        if len(self.times_s) != len(self.values) or not self.times_s:
            raise ConfigError(f"{prefix}.values", "needs one value per entry of times_s")
        if self.times_s[0] != 0.0 or any(b <= a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise ConfigError(f"{prefix}.times_s", "must start at 0 and increase strictly")

    def at(self, t: float) -> tuple[float, float, float]:
        return self.values[max(bisect_left(self.times_s, t) - 1, 0)], 0.0, 0.0


@dataclass(frozen=True, kw_only=True)
class Pulse:
    """Square wave between low and high, starting high: high on (n T, (n + duty) T], low after."""

    kind: str = param("pulse")
    low: float = param("main-output unit")
    high: float = param("main-output unit")
    period_s: float = param("s", gt=0.0)
    duty: float = param("fraction of the period at `high`", default=0.5, gt=0.0, lt=1.0)

    def at(self, t: float) -> tuple[float, float, float]:
        phase = (t % self.period_s) / self.period_s
        if phase == 0.0 and t > 0.0:
            phase = 1.0  # the end of the period before (its low part), not the start of the next
        return (self.high if phase <= self.duty else self.low), 0.0, 0.0


@dataclass(frozen=True, kw_only=True)
class Sinusoid:
    """low + (high - low)(1 - cos(2 pi f t))/2: starts at `low` with zero slope."""

    kind: str = param("sinusoid")
    low: float = param("main-output unit")
    high: float = param("main-output unit")
    frequency_hz: float = param("Hz", gt=0.0)

    def at(self, t: float) -> tuple[float, float, float]:
        w = 2.0 * math.pi * self.frequency_hz
        half = 0.5 * (self.high - self.low)
        return (self.low + half * (1.0 - math.cos(w * t)), half * w * math.sin(w * t), half * w * w * math.cos(w * t))


@dataclass(frozen=True, kw_only=True)
class Triangle:
    """Triangle wave from low up to high and back, one period each cycle."""

    kind: str = param("triangle")
    low: float = param("main-output unit")
    high: float = param("main-output unit")
    period_s: float = param("s", gt=0.0)

    def at(self, t: float) -> tuple[float, float, float]:
        phase = (t % self.period_s) / self.period_s
        slope = 2.0 * (self.high - self.low) / self.period_s
        if phase < 0.5:
            return self.low + 2.0 * phase * (self.high - self.low), slope, 0.0
        return self.high - 2.0 * (phase - 0.5) * (self.high - self.low), -slope, 0.0


@dataclass(frozen=True, kw_only=True)
class SineThenSawtooth:
    """fuzzy-ESO paper Eq. 48, Experiment 1: A (sin(w (t - t0)) + 1) until t1, then
    offset + |B sawtooth(w (t - t1))| (MATLAB's sawtooth: -1 -> 1 over 2 pi)."""

    kind: str = param("sine_then_sawtooth")
    amplitude: float = param("A (26 N)")
    omega_rad_s: float = param("w (pi/5)", gt=0.0)
    phase_s: float = param("t0 (2.5 s)")
    switch_s: float = param("t1 (5 s)")
    offset: float = param("15 N")
    sawtooth_amplitude: float = param("B (37 N)")

    def at(self, t: float) -> tuple[float, float, float]:
        w = self.omega_rad_s
        if t <= self.switch_s:
            arg = w * (t - self.phase_s)
            return (
                self.amplitude * (math.sin(arg) + 1.0),
                self.amplitude * w * math.cos(arg),
                -self.amplitude * w * w * math.sin(arg),
            )
        phase = (w * (t - self.switch_s)) / (2.0 * math.pi) % 1.0
        saw = 2.0 * phase - 1.0
        slope = self.sawtooth_amplitude * 2.0 * w / (2.0 * math.pi) * (1.0 if saw >= 0.0 else -1.0)
        return self.offset + abs(self.sawtooth_amplitude * saw), slope, 0.0


@dataclass(frozen=True, kw_only=True)
class SineWithOffset:
    """fuzzy-ESO paper Eq. 48, Experiment 2: A (sin(w (t - t0)) + 1) until t1, then
    offset + B (sin(w (t - t0)) + 1)."""

    kind: str = param("sine_with_offset")
    amplitude: float = param("A (30 N)")
    omega_rad_s: float = param("w (4 pi / 25)", gt=0.0)
    phase_s: float = param("t0 (3.125 s)")
    switch_s: float = param("t1 (6.25 s)")
    offset: float = param("17 N")
    second_amplitude: float = param("B (21.5 N)")

    def at(self, t: float) -> tuple[float, float, float]:
        w, arg = self.omega_rad_s, self.omega_rad_s * (t - self.phase_s)
        a, base = (self.amplitude, 0.0) if t <= self.switch_s else (self.second_amplitude, self.offset)
        return base + a * (math.sin(arg) + 1.0), a * w * math.cos(arg), -a * w * w * math.sin(arg)


SCENARIO_KINDS: dict[str, type] = {
    "steps": Steps,
    "pulse": Pulse,
    "sinusoid": Sinusoid,
    "triangle": Triangle,
    "sine_then_sawtooth": SineThenSawtooth,
    "sine_with_offset": SineWithOffset,
}


class ReferenceGenerator:
    """A scenario evaluated for all output channels (the main one carries the scenario)."""

    def __init__(self, scenario: Any, outputs: int) -> None:
        self.scenario = scenario
        self.outputs = outputs
        self._at: Callable[[float], tuple[float, float, float]] = scenario.at
        self._rest = (0.0,) * (outputs - 1)

    def __call__(self, t_s: float) -> Reference:
        pos, vel, acc = self._at(t_s)
        rest = self._rest  # the other channels' zero references
        return Reference(
            np.array([pos, *rest], dtype=float),
            np.array([vel, *rest], dtype=float),
            np.array([acc, *rest], dtype=float),
        )


def load_scenario(parameters: Mapping[str, Any], name: str, outputs: int) -> ReferenceGenerator:
    """The scenario `scenarios.<name>` of a rig parameter mapping, validated."""
    from pam_interfaces.rig import named_block

    block = named_block(parameters, "scenarios", name)
    prefix = f"scenarios.{name}"
    kind = block.get("kind")
    if kind not in SCENARIO_KINDS:
        raise ConfigError(f"{prefix}.kind", f"unknown kind {kind!r} (known: {', '.join(SCENARIO_KINDS)})")
    return ReferenceGenerator(load_section(SCENARIO_KINDS[kind], block, prefix), outputs)
