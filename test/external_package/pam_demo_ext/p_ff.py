"""P control of the main output with a static feed-forward: u = Kff r + Kp (r - y), clamped.

Kff = 1 / (static gain of the plant, m per Pa) makes the steady-state error zero on a plant of
that gain; Kp shortens the transient and halves what a gain mismatch leaves.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.laws import control_law
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference


@dataclass(frozen=True, kw_only=True)
class PFfConfig:
    """A `controllers.<name>` block with `law: p_ff`."""

    law: str = param("p_ff")
    kp_pa_per_m: float = param("Pa per m of error; proportional gain", ge=0.0)
    feedforward_pa_per_m: float = param("Pa per m of reference; 1 / the plant's static gain", ge=0.0)
    output_min_pa: float = param("Pa; lower clamp of u")
    output_max_pa: float = param("Pa; upper clamp of u")

    def validate(self, prefix: str) -> None:
        if self.output_min_pa >= self.output_max_pa:
            raise ConfigError(f"{prefix}.output_min_pa", "output range is inverted or empty")


class PFf:
    """Stateless: the command depends on this tick's reference and measurement only."""

    def __init__(self, config: PFfConfig) -> None:
        self.config = config

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Nothing to align: no integrator, no filter."""

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        c = self.config
        r = float(reference.position[0])
        u = c.feedforward_pa_per_m * r + c.kp_pa_per_m * (r - float(measurement.position[0]))
        return np.array([min(max(u, c.output_min_pa), c.output_max_pa)])


@control_law("p_ff", "P on the main output plus a static feed-forward (pam-demo-ext)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> PFf:
    if len(rig.chambers) != 1:
        raise ConfigError("rig.chambers", f"law p_ff drives one chamber, the rig has {len(rig.chambers)}")
    return PFf(load_section(PFfConfig, block, prefix))
