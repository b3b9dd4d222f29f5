"""Output-error fit of model parameters to recorded bags: scipy `least_squares`, errors, identifiability.

Residual: simulated minus recorded, per bag, per compared channel (every output position;
each chamber pressure when the replay runs the model's regulator dynamics), each channel
divided by its weight sigma_c. Two passes: the first with sigma_c = the recorded channel's
standard deviation (puts channels of different units on one scale), the second with sigma_c
= that channel's residual RMS after the first pass (an estimate of its noise level, so that
the weighted residuals are about unit variance and the channels count by their information).

The solver works on z = value / start value (every parameter about 1), inside the schema's
bounds. Standard errors: cov = s^2 (J^T J)^-1 with J the weighted Jacobian at the solution and
s^2 = sum r^2 / (m - n), the usual Gauss-Newton covariance; they hold for white residuals
(sensor noise on a model that can match the rig) and are optimistic otherwise.

Identifiability, checked before fitting: the Jacobian at the start values by central
differences, columns scaled to unit norm; a parameter that moves no compared channel, or
a set whose columns are (nearly) linearly dependent (smallest / largest singular value below
1e-5), is refused naming the parameters, because the data cannot tell them apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import RigConfig
from pam_tools.calibrate.parameters import FitParameter, with_values
from pam_tools.calibrate.recording import Recording, RecordingError
from pam_tools.calibrate.replay import Simulated, simulate

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
COLLINEAR_RATIO = 1e-5  # smallest / largest singular value of the column-scaled Jacobian
CHECK_STEP = 1e-4  # relative step of the central differences of the identifiability check
FIT_STEP = 1e-6  # relative forward-difference step of the solver's Jacobian
PENALTY = 1e3  # weighted residual of a trial point the model refuses (outside its validate())


class IdentifiabilityError(ValueError):
    """The named parameters cannot be told apart (or have no effect) in these bags."""


@dataclass
class Problem:
    """What to fit: the rig, its plant section, the parameters, the bags and the residual options."""

    rig: RigConfig
    plant_section: Mapping[str, Any]
    parameters: list[FitParameter]
    recordings: list[Recording]
    input_kind: str = "applied"
    initial: str = "recorded"
    loss: str = "linear"
    f_scale: float = 1.0
    restart_every: int = 0  # ticks between restarts from the recorded state (0: one simulation per bag)

    @property
    def compare_pressure(self) -> bool:
        """Chamber pressures are outputs of the model only when it runs its regulator dynamics."""
        return self.input_kind == "applied"

    def channel_names(self) -> list[str]:
        names = list(self.rig.outputs)
        return names + [f"pressure.{c}" for c in self.rig.chambers] if self.compare_pressure else names

    def start(self) -> np.ndarray:
        return np.array([p.get(self.plant_section["params"]) for p in self.parameters])

    def section(self, values: np.ndarray) -> dict[str, Any]:
        return with_values(self.plant_section, self.parameters, [float(v) for v in values])

    def recorded(self, recording: Recording) -> np.ndarray:
        """Compared channels of a recording, [tick, channel]."""
        columns = [recording.outputs]
        if self.compare_pressure:
            columns.append(recording.measured_pa)
        return np.hstack(columns)

    def simulated(self, values: np.ndarray, recording: Recording) -> np.ndarray:
        sim = self.simulate(values, recording)
        return np.hstack([sim.outputs, sim.pressures]) if self.compare_pressure else sim.outputs

    def simulate(self, values: np.ndarray, recording: Recording) -> Simulated:
        return simulate(self.rig, self.section(values), recording, self.input_kind, self.initial, self.restart_every)


@dataclass
class FitResult:
    """Fitted values, standard errors, correlation and the solver's account."""

    names: list[str]
    start: np.ndarray
    values: np.ndarray
    standard_errors: np.ndarray
    correlation: np.ndarray
    channel_sigma: dict[str, float]
    cost: float
    evaluations: int
    message: str
    residual_dof: int
    warnings: list[str] = field(default_factory=list)


def _weighted(problem: Problem, values: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    parts = []
    for recording in problem.recordings:
        recorded = problem.recorded(recording)
        mask = np.isfinite(recorded)
        try:
            simulated = problem.simulated(values, recording)
        except RecordingError:
            raise
        except (ConfigError, ValueError, ZeroDivisionError, OverflowError):  # the model refuses this trial point
            parts.append(np.full(int(mask.sum()), PENALTY))
            continue
        residual = (simulated - np.where(mask, recorded, 0.0)) / sigma
        parts.append(residual[mask])
    out = np.concatenate(parts)
    out[~np.isfinite(out)] = PENALTY
    return out


def _channel_rms(problem: Problem, values: np.ndarray) -> np.ndarray:
    squares = np.zeros(len(problem.channel_names()))
    counts = np.zeros(len(squares))
    for recording in problem.recordings:
        recorded = problem.recorded(recording)
        error = problem.simulated(values, recording) - recorded
        ok = np.isfinite(error)
        squares += np.where(ok, error, 0.0).__pow__(2).sum(axis=0)
        counts += ok.sum(axis=0)
    return np.sqrt(squares / np.maximum(counts, 1))


def _recorded_spread(problem: Problem) -> np.ndarray:
    stacked = np.vstack([problem.recorded(r) for r in problem.recordings])
    spread = np.nanstd(stacked, axis=0)
    return np.where(spread > 0.0, spread, 1.0)


def check_identifiable(problem: Problem, sigma: np.ndarray | None = None) -> np.ndarray:
    """Central-difference Jacobian at the start values (z units); raises IdentifiabilityError."""
    sigma = _recorded_spread(problem) if sigma is None else sigma
    start = problem.start()
    scale = np.where(start != 0.0, np.abs(start), 1.0)
    columns = []
    for j in range(len(start)):
        step = np.zeros(len(start))
        step[j] = CHECK_STEP * scale[j]
        plus = _weighted(problem, start + step, sigma)
        minus = _weighted(problem, start - step, sigma)
        columns.append((plus - minus) / (2.0 * CHECK_STEP))
    jacobian = np.column_stack(columns)
    norms = np.linalg.norm(jacobian, axis=0)
    names = [p.name for p in problem.parameters]
    dead = [names[j] for j in range(len(names)) if norms[j] <= 1e-12 * max(float(norms.max()), 1e-300)]
    if dead:
        raise IdentifiabilityError(
            f"{', '.join(dead)} {'has' if len(dead) == 1 else 'have'} no effect on the "
            "recorded outputs of these bags: not identifiable (drop them from --params)"
        )
    if len(names) > 1:
        _, singular, right = np.linalg.svd(jacobian / norms, full_matrices=False)
        ratio = singular[-1] / singular[0]
        if ratio < COLLINEAR_RATIO:
            direction = right[-1]
            involved = [names[j] for j in np.argsort(-np.abs(direction)) if abs(direction[j]) > 0.15]
            raise IdentifiabilityError(
                f"{', '.join(involved)} are not identifiable together from these bags: their effects on the outputs "
                f"are collinear (singular value ratio {ratio:.1e} < {COLLINEAR_RATIO:g}); fit all but one of them, "
                "or record an excitation that separates them"
            )
    return jacobian


def fit(problem: Problem, check: bool = True) -> FitResult:
    """Least-squares fit of `problem.parameters` (two passes, see the module docstring)."""
    if problem.loss not in LOSSES:
        raise ConfigError("--loss", f"must be one of {', '.join(LOSSES)}, got {problem.loss!r}")
    start = problem.start()
    scale = np.where(start != 0.0, np.abs(start), 1.0)
    lower = np.array([p.lower for p in problem.parameters]) / scale
    upper = np.array([p.upper for p in problem.parameters]) / scale
    lower, upper = np.minimum(lower, upper), np.maximum(lower, upper)  # a negative start flips them
    z0 = np.clip(start / scale, lower, upper)
    sigma = _recorded_spread(problem)
    if check:
        check_identifiable(problem, sigma)
    evaluations = 0
    result = None
    for first_pass in (True, False):
        if not first_pass:
            rms = _channel_rms(problem, z0 * scale)
            sigma = np.where(rms > 0.0, rms, sigma * 1e-6)

        def residuals(z: np.ndarray, s: np.ndarray = sigma) -> np.ndarray:
            return _weighted(problem, z * scale, s)

        result = least_squares(
            residuals,
            z0,
            bounds=(lower, upper),
            method="trf",
            loss=problem.loss,  # type: ignore[arg-type]  # one of LOSSES (checked above)
            f_scale=problem.f_scale,
            diff_step=FIT_STEP,  # type: ignore[arg-type]  # a scalar is array_like (the stubs want a sequence)
            x_scale=1.0,
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=200,
        )
        evaluations += int(result.nfev)
        z0 = result.x
    assert result is not None
    residual = result.fun
    m, n = len(residual), len(z0)
    dof = max(m - n, 1)
    s2 = float(residual @ residual) / dof
    jacobian = result.jac
    _, singular, right = np.linalg.svd(jacobian, full_matrices=False)  # type: ignore[arg-type]  # dense: no jac_sparsity
    inverse = (right.T / np.maximum(singular, 1e-300) ** 2) @ right
    cov_z = s2 * inverse
    se = np.sqrt(np.maximum(np.diag(cov_z), 0.0)) * scale
    d = np.sqrt(np.maximum(np.diag(cov_z), 1e-300))
    correlation = cov_z / np.outer(d, d)
    names = [p.name for p in problem.parameters]
    warnings = []
    for i in range(n):
        for j in range(i + 1, n):
            if abs(correlation[i, j]) > 0.99:
                warnings.append(
                    f"{names[i]} and {names[j]} are strongly correlated ({correlation[i, j]:+.4f}): "
                    "their standard errors are large together"
                )
    at_bound = [names[i] for i in range(n) if result.active_mask[i] != 0]
    if at_bound:
        warnings.append(f"at a schema bound: {', '.join(at_bound)} (the standard errors there mean little)")
    return FitResult(
        names=names,
        start=start,
        values=z0 * scale,
        standard_errors=se,
        correlation=correlation,
        channel_sigma=dict(zip(problem.channel_names(), (float(s) for s in sigma), strict=True)),
        cost=float(result.cost),
        evaluations=evaluations,
        message=str(result.message),
        residual_dof=dof,
        warnings=warnings,
    )
