"""A simulated plant behind the fake DAQ: written volts -> plant -> read volts, one period per read."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pam_hw.channels import DaqConfig
from pam_sim.plant import Plant


def simulated_plant_step(
    plant: Plant, config: DaqConfig, chambers: list[str]
) -> Callable[[dict[str, float]], tuple[dict[str, float], dict[str, int]]]:
    """The fake backend's `plant_step`: the first read measures the rest state, each later one first
    advances the plant one period with the pressures the written volts command."""
    first = [True]

    def step(volts: dict[str, float]) -> tuple[dict[str, float], dict[str, int]]:
        if not first[0]:
            pressures = [
                (volts[c] - config.analog_outputs[c].offset_v) * config.analog_outputs[c].pa_per_volt for c in chambers
            ]
            plant.advance(np.array(pressures))
        first[0] = False
        m = plant.measure()
        readings = {}
        for name, channel in config.analog_inputs.items():
            source = m.position if channel.role == "output" else m.pressure_pa
            readings[name] = channel.to_volts(float(source[channel.index]))
        counts = {
            name: math.floor(m.position[e.output_index] * e.counts_per_rev / (2 * math.pi) + 0.5)
            for name, e in config.encoder.items()
        }
        return readings, counts

    return step
