"""The direct inverse hysteresis model of the fuzzy-ESO paper (Eq. 9-10): desired force -> pressure.

    p_d(t) = sum_{i=1..m} c_i f_d(t)^i + sum_{i=1..n} w_i S_i[F_d](t),   f_d = k_h F_d

with the paper's play operator S_i (Eq. 10), on a monotone piece of F_d:

    S_i = max(f_d - r_i, S_i(t_i))  while F_d rises
    S_i = min(f_d, S_i(t_i))        while F_d falls
    S_i = S_i(t_i)                  while F_d is constant

The model is linear in (c, w) for a given k_h and thresholds r, so identification is a
bounded linear least-squares problem (w_1 > 0, w_j < 0 for j >= 2, as the paper requires).

The model knows contact forces F >= 0 only (a tool pressing on a surface): `contact_force`
clips at 0, and identification (`regressors`) and the online model use the same clip. Fitted
on the unclipped noisy force (negative samples around 0 N before contact drive the play
operators below anything the planner ever feeds them), it would predict a pressure biased by
about 2 N of force in closed loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np

from pam_interfaces.config import ConfigError, param


@dataclass(frozen=True, kw_only=True)
class InverseHysteresisConfig:
    """Parameters of Eq. 9 (pressure in bar, force in N)."""

    k_h: float = param("1/N; f_d = k_h F_d, 0 < k_h <= 1", gt=0.0, le=1.0)
    thresholds: tuple[float, ...] = param("r_i of the play operators (in f_d units)")
    poly: tuple[float, ...] = param("bar; c_1 .. c_m of the saturation polynomial")
    weights: tuple[float, ...] = param("bar; w_1 .. w_n of the play operators")

    def validate(self, prefix: str) -> None:
        if len(self.thresholds) != len(self.weights):
            raise ConfigError(f"{prefix}.weights", "needs one weight per threshold")
        if any(r < 0.0 for r in self.thresholds):
            raise ConfigError(f"{prefix}.thresholds", "must be >= 0")


@overload
def contact_force(force_n: np.ndarray) -> np.ndarray: ...
@overload
def contact_force(force_n: float) -> float: ...
def contact_force(force_n: np.ndarray | float) -> np.ndarray | float:
    """The force the model sees: F >= 0 (identification and planner alike)."""
    return np.maximum(force_n, 0.0)


class PlayOperators:
    """The n play operators of Eq. 10, stepped one sample at a time."""

    def __init__(self, thresholds: Sequence[float]) -> None:
        self.r = np.asarray(thresholds, dtype=float)
        self.state = np.zeros(len(self.r))
        self._last: float | None = None

    def reset(self, f0: float = 0.0) -> None:
        self.state = np.minimum(np.maximum(f0 - self.r, 0.0), f0)
        self._last = f0

    def __call__(self, f: float) -> np.ndarray:
        if self._last is None:
            self.reset(f)
        elif f > self._last:
            self.state = np.maximum(f - self.r, self.state)
        elif f < self._last:
            self.state = np.minimum(f, self.state)
        self._last = f
        return self.state.copy()


def regressors(forces: np.ndarray, k_h: float, thresholds: Sequence[float], degree: int) -> np.ndarray:
    """Rows [f, f^2, .., f^m, S_1, .., S_n] of Eq. 9 for a force series (identification)."""
    plays = PlayOperators(thresholds)
    f = k_h * contact_force(np.asarray(forces, dtype=float))
    plays.reset(float(f[0]))
    rows = np.empty((len(f), degree + len(plays.r)))
    for k, fk in enumerate(f):
        rows[k, :degree] = fk ** np.arange(1, degree + 1)
        rows[k, degree:] = plays(float(fk))
    return rows


class DirectInverseHysteresis:
    """Eq. 9 evaluated online: desired contact force [N] -> desired pressure [bar]."""

    def __init__(self, config: InverseHysteresisConfig) -> None:
        self.config = config
        self.poly = np.asarray(config.poly, dtype=float)
        self.weights = np.asarray(config.weights, dtype=float)
        self.plays = PlayOperators(config.thresholds)
        self.powers = np.arange(1, len(self.poly) + 1)

    def reset(self, force_n: float = 0.0) -> None:
        self.plays.reset(self.config.k_h * float(contact_force(force_n)))

    def __call__(self, force_n: float) -> float:
        f = self.config.k_h * float(contact_force(force_n))
        return float(self.poly @ (f**self.powers) + self.weights @ self.plays(f))


def classical_play(values: np.ndarray, thresholds: Sequence[float]) -> np.ndarray:
    """Classical play operators H_r (backlash): H = max(v - r, min(v + r, H_prev)), one column per r."""
    r = np.asarray(thresholds, dtype=float)
    out = np.empty((len(values), len(r)))
    state = np.clip(np.zeros(len(r)), values[0] - r, values[0] + r)
    for k, v in enumerate(values):
        state = np.maximum(v - r, np.minimum(v + r, state))
        out[k] = state
    return out


def comparison_model(plays: np.ndarray, poly: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """fuzzy-ESO paper Eq. 44 (the model of its ref. [14]): p = sum_i c_i (sum_j w_j H_rj)^i."""
    inner = plays @ weights
    return sum(c * inner ** (i + 1) for i, c in enumerate(poly))
