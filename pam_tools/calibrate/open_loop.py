"""Open-loop pressure law for excitation runs (law `open_loop`): p_i = bias_i + gain_i r(t).

The papers identify their muscles open loop: the CFTOC paper's pressure steps (Eq. 20-23),
the fuzzy-ESO paper's valve input of Eq. 43, the ZN paper's staircase of steady states. In
a run of this law the scenario's value r(t) of the main output is read as a pressure in Pa
(the reference topic then carries Pa, not the output's unit), and the measurement is not
used. The regulator still applies every limit (range, slew, watchdog), as for any law.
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
class OpenLoopConfig:
    """A `controllers.<name>` block with `law: open_loop`."""

    law: str = param("open_loop")
    chamber_bias_pa: tuple[float, ...] = param("Pa per chamber; p_i = bias_i + gain_i r", default=[0.0])
    chamber_gain: tuple[float, ...] = param("Pa per Pa of r, per chamber", default=[1.0])

    def validate(self, prefix: str) -> None:
        if len(self.chamber_bias_pa) != len(self.chamber_gain):
            raise ConfigError(f"{prefix}.chamber_gain", "needs one entry per chamber_bias_pa entry")


class OpenLoop:
    """The scenario value as chamber pressures; stateless, so reset has nothing to do."""

    def __init__(self, config: OpenLoopConfig) -> None:
        self.bias = np.asarray(config.chamber_bias_pa, dtype=float)
        self.gain = np.asarray(config.chamber_gain, dtype=float)

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Nothing to align: the command depends on the reference only."""

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        return self.bias + self.gain * float(reference.position[0])


@control_law("open_loop", "open-loop pressures bias + gain r(t): the calibration tools' excitation law (pam-identify)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> OpenLoop:
    """Entry point: an open-loop law with one bias and gain per chamber of the rig."""
    config = load_section(OpenLoopConfig, block, prefix)
    if len(config.chamber_gain) != len(rig.chambers):
        raise ConfigError(
            f"{prefix}.chamber_gain", f"has {len(config.chamber_gain)} entries for {len(rig.chambers)} chambers"
        )
    return OpenLoop(config)
