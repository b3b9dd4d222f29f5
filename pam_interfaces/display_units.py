"""Display units of the rigs' channels: what plots and the live view show (mm, deg, N, bar).

The graph carries SI (m, rad, N, Pa); people read a PAM rig in mm, degrees, newtons and bar.
One table maps a channel's kind to its display unit and the factor from SI, and one
function tells a channel's kind from its name (the rig YAMLs name channels, not kinds:
`contraction`, `ankle`, `contact_force`, ...). A channel of unknown kind is shown as
recorded and labelled so, never as "SI".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np

from pam_interfaces.units import PA_PER_BAR


@dataclass(frozen=True)
class DisplayUnit:
    """How a kind of quantity is shown: unit label and the factor that turns SI into it."""

    kind: str
    unit: str
    scale: float  # display value = SI value * scale

    @overload
    def show(self, si_value: np.ndarray) -> np.ndarray: ...
    @overload
    def show(self, si_value: float) -> float: ...
    def show(self, si_value: float | np.ndarray) -> float | np.ndarray:
        """The SI value (or array) in this unit."""
        return si_value * self.scale

    @property
    def rate_unit(self) -> str:
        """Unit of the channel's time derivative, e.g. mm/s."""
        return f"{self.unit}/s" if self.kind != "unknown" else "as recorded, per s"


UNITS: dict[str, DisplayUnit] = {
    "length": DisplayUnit("length", "mm", 1e3),
    "angle": DisplayUnit("angle", "deg", 180.0 / math.pi),
    "force": DisplayUnit("force", "N", 1.0),
    "torque": DisplayUnit("torque", "N m", 1.0),
    "pressure": DisplayUnit("pressure", "bar", 1.0 / PA_PER_BAR),
    "unknown": DisplayUnit("unknown", "as recorded", 1.0),
}

# The output channels of the shipped rigs (config/*.yaml `rig.outputs`, see the comments there).
CHANNEL_KINDS: dict[str, str] = {
    "contraction": "length",  # single_pam, single_pam_horizontal: m
    "piston": "length",  # cylinder_force: m
    "muscle1_length": "length",  # dual_pam_arm: m
    "muscle2_length": "length",
    "ankle": "angle",  # ankle: rad
    "shoulder": "angle",  # dual_pam_arm: rad
    "elbow": "angle",
    "contact_force": "force",  # cylinder_force: N
}

# Name rules for channels of other rigs: first match wins.
_SUFFIX_KINDS: tuple[tuple[str, str], ...] = (
    ("torque", "torque"),
    ("force", "force"),
    ("pressure", "pressure"),
    ("length", "length"),
    ("position", "length"),
    ("displacement", "length"),
    ("contraction", "length"),
    ("angle", "angle"),
    ("joint", "angle"),
)


def channel_kind(name: str) -> str:
    """Kind of an output channel (length, angle, force, torque, pressure, unknown) from its name."""
    if name in CHANNEL_KINDS:
        return CHANNEL_KINDS[name]
    lowered = name.lower()
    for word, kind in _SUFFIX_KINDS:
        if word in lowered:
            return kind
    return "unknown"


def display_unit(name: str) -> DisplayUnit:
    """The display unit of output channel `name`."""
    return UNITS[channel_kind(name)]


PRESSURE = UNITS["pressure"]
