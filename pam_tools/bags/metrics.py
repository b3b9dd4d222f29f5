"""Tracking and step-response metrics on sampled signals (arrays in, numbers out).

Step metrics are computed per segment of constant reference: the step is the change
of reference at the segment start; bands are a fraction of the step size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TrackingMetrics:
    rmse: float
    max_abs_error: float
    mean_abs_error: float
    iae: float


@dataclass(frozen=True)
class StepMetrics:
    start_s: float
    initial: float
    target: float
    rise_time_s: float | None  # 10 % -> 90 % of the step
    settling_time_2pct_s: float | None
    settling_time_5pct_s: float | None
    overshoot_pct: float
    steady_state_error: float  # mean of target - y over the last 10 % of the segment
    steady_state_error_pct: float


def tracking(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> TrackingMetrics:
    """RMSE, max and mean absolute error, and the integral of |e| (trapezoidal)."""
    e = np.asarray(r, dtype=float) - np.asarray(y, dtype=float)
    abs_e = np.abs(e)
    iae = float(np.sum(0.5 * (abs_e[1:] + abs_e[:-1]) * np.diff(t))) if len(t) > 1 else 0.0
    return TrackingMetrics(float(np.sqrt(np.mean(e * e))), float(abs_e.max()), float(abs_e.mean()), iae)


def settling_time(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float | None:
    """Time from t[0] after which |y - target| stays within `band`; None if it never does."""
    outside = np.nonzero(np.abs(y - target) > band)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    if last == len(y) - 1:
        return None
    return float(t[last + 1] - t[0])


def step_response(t: np.ndarray, y: np.ndarray, initial: float, target: float) -> StepMetrics:
    """Metrics of one step from `initial` to `target` sampled at t (t[0] = step time)."""
    step = target - initial
    size = abs(step) if step != 0.0 else 1.0
    direction = 1.0 if step >= 0.0 else -1.0
    progress = (y - initial) * direction / size
    rise = None
    above10 = np.nonzero(progress >= 0.1)[0]
    above90 = np.nonzero(progress >= 0.9)[0]
    if len(above10) and len(above90):
        rise = float(t[above90[0]] - t[above10[0]])
    overshoot = max(float(np.max(progress)) - 1.0, 0.0) * 100.0
    tail = max(len(y) // 10, 1)
    sse = float(np.mean(target - y[-tail:]))
    return StepMetrics(
        start_s=float(t[0]),
        initial=float(initial),
        target=float(target),
        rise_time_s=rise,
        settling_time_2pct_s=settling_time(t, y, target, 0.02 * size),
        settling_time_5pct_s=settling_time(t, y, target, 0.05 * size),
        overshoot_pct=overshoot,
        steady_state_error=sse,
        steady_state_error_pct=abs(sse) / abs(target) * 100.0 if target != 0.0 else float("nan"),
    )


def step_segments(t: np.ndarray, y: np.ndarray, r: np.ndarray, initial: float | None = None) -> list[StepMetrics]:
    """Step metrics of every segment over which the reference is constant.

    The first segment steps from `initial` (default: the first measurement).
    """
    changes = np.nonzero(np.diff(r) != 0.0)[0] + 1
    starts = np.concatenate(([0], changes))
    ends = np.concatenate((changes, [len(r)]))
    if len(starts) > 0.2 * len(r):  # a continuously moving reference has no steps
        return []
    results = []
    for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
        if b - a < 3:
            continue
        before = (float(y[0]) if initial is None else initial) if i == 0 else float(r[a - 1])
        results.append(step_response(t[a:b], y[a:b], before, float(r[a])))
    return results


def summary(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> dict[str, Any]:
    """Tracking metrics plus step metrics (if the reference is piecewise constant), as a dict."""
    steps = step_segments(t, y, r)
    return {"tracking": asdict(tracking(t, y, r)), "steps": [asdict(s) for s in steps]}
