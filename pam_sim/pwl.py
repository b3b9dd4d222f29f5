"""Piecewise-linear tables y(p), clamped at both ends: how the papers tabulate S(P), D(P)."""

from __future__ import annotations

import itertools
from bisect import bisect_right
from collections.abc import Sequence

from pam_interfaces.config import ConfigError


class PiecewiseLinear:
    """y(x) by linear interpolation between breakpoints, held constant outside them."""

    def __init__(self, xs: Sequence[float], ys: Sequence[float], key: str) -> None:
        if len(xs) != len(ys):
            raise ConfigError(key, f"{len(xs)} breakpoints but {len(ys)} values")
        if len(xs) < 1:
            raise ConfigError(key, "needs at least one breakpoint")
        if any(b <= a for a, b in itertools.pairwise(xs)):
            raise ConfigError(key, "breakpoints must be strictly increasing")
        self.xs = [float(x) for x in xs]
        self.ys = [float(y) for y in ys]
        self._slopes = [
            (y1 - y0) / (x1 - x0) for x0, x1, y0, y1 in zip(self.xs, self.xs[1:], self.ys, self.ys[1:], strict=False)
        ]

    def __call__(self, x: float) -> float:
        xs = self.xs
        if x <= xs[0]:
            return self.ys[0]
        if x >= xs[-1]:
            return self.ys[-1]
        i = bisect_right(xs, x) - 1
        return self.ys[i] + self._slopes[i] * (x - xs[i])
