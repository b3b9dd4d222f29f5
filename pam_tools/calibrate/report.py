"""Fit quality per bag (NRMSE, VAF, max error), recorded vs simulated plots, the YAML overlay.

Definitions, per compared channel over the ticks where the bag has a value:
NRMSE = RMS(simulated - recorded) / (max - min of recorded), in %;
VAF = (1 - var(recorded - simulated) / var(recorded)) x 100 %;
max error = max |simulated - recorded|, in the channel's display unit.
Display units are the rig's: mm for lengths, deg for angles, N for forces, bar for pressures.
"""

from __future__ import annotations

import json
import math
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pam_tools.calibrate.fit import FitResult, Problem

# output channel -> (display unit, factor from SI); channels not listed are shown in SI
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "contraction": ("mm", 1e3),
    "piston": ("mm", 1e3),
    "muscle1_length": ("mm", 1e3),
    "muscle2_length": ("mm", 1e3),
    "ankle": ("deg", 180.0 / math.pi),
    "shoulder": ("deg", 180.0 / math.pi),
    "elbow": ("deg", 180.0 / math.pi),
    "contact_force": ("N", 1.0),
}
BAR = ("bar", 1e-5)


def display_unit(channel: str) -> tuple[str, float]:
    if channel.startswith("pressure."):
        return BAR
    return DISPLAY_UNITS.get(channel, ("SI", 1.0))


@dataclass
class ChannelQuality:
    channel: str
    unit: str
    nrmse_pct: float
    vaf_pct: float
    max_error: float  # display unit


def quality(recorded: np.ndarray, simulated: np.ndarray, channels: list[str]) -> list[ChannelQuality]:
    """Per channel NRMSE, VAF and max error of one bag."""
    rows = []
    for j, channel in enumerate(channels):
        ok = np.isfinite(recorded[:, j]) & np.isfinite(simulated[:, j])
        rec, sim = recorded[ok, j], simulated[ok, j]
        unit, factor = display_unit(channel)
        error = sim - rec
        span = float(rec.max() - rec.min()) if len(rec) else 0.0
        variance = float(np.var(rec)) if len(rec) else 0.0
        rows.append(
            ChannelQuality(
                channel,
                unit,
                nrmse_pct=100.0 * float(np.sqrt(np.mean(error**2))) / span if span > 0.0 else math.nan,
                vaf_pct=100.0 * (1.0 - float(np.var(error)) / variance) if variance > 0.0 else math.nan,
                max_error=float(np.max(np.abs(error))) * factor if len(error) else math.nan,
            )
        )
    return rows


def bag_quality(problem: Problem, values: np.ndarray) -> dict[str, list[ChannelQuality]]:
    """Quality of every bag of `problem` with the parameters at `values`."""
    return {
        str(r.bag): quality(problem.recorded(r), problem.simulated(values, r), problem.channel_names())
        for r in problem.recordings
    }


def plot_bags(problem: Problem, values: np.ndarray, directory: Path, label: str) -> list[Path]:
    """One PNG per bag: recorded vs simulated for each compared channel, in display units."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    channels = problem.channel_names()
    files = []
    for index, recording in enumerate(problem.recordings):
        recorded, simulated = problem.recorded(recording), problem.simulated(values, recording)
        fig, axes = plt.subplots(
            len(channels),
            2,
            figsize=(13, 2.4 * len(channels) + 0.6),
            sharex=True,
            squeeze=False,
            gridspec_kw={"width_ratios": (3, 2)},
        )
        for j, channel in enumerate(channels):
            unit, factor = display_unit(channel)
            ax, err = axes[j, 0], axes[j, 1]
            ax.plot(recording.t_s, recorded[:, j] * factor, lw=1.0, label="recorded")
            ax.plot(recording.t_s, simulated[:, j] * factor, "--", lw=1.0, label=f"simulated ({label})")
            ax.set_ylabel(f"{channel} ({unit})")
            ax.legend(loc="best", fontsize=8)
            err.plot(recording.t_s, (simulated[:, j] - recorded[:, j]) * factor, lw=0.6, color="C3")
            err.set_ylabel(f"simulated - recorded ({unit})")
            for a in (ax, err):
                a.grid(True, alpha=0.3)
        axes[0, 0].set_title(f"{recording.bag}: recorded vs simulated")
        axes[0, 1].set_title("error")
        for a in axes[-1]:
            a.set_xlabel("time (s)")
        fig.tight_layout()
        path = directory / f"{label}_{index:02d}_{recording.bag.parent.name or 'bag'}_{recording.bag.name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files


def quality_table(qualities: dict[str, list[ChannelQuality]]) -> str:
    lines = ["| bag | channel | NRMSE (%) | VAF (%) | max error |", "|---|---|---|---|---|"]
    for bag, rows in qualities.items():
        for row in rows:
            lines.append(
                f"| {bag} | {row.channel} | {row.nrmse_pct:.3f} | {row.vaf_pct:.4f} | {row.max_error:.4g} {row.unit} |"
            )
    return "\n".join(lines)


def parameter_table(result: FitResult) -> str:
    lines = ["| parameter | start | fitted | standard error | change |", "|---|---|---|---|---|"]
    for name, start, value, se in zip(result.names, result.start, result.values, result.standard_errors, strict=True):
        change = 100.0 * (value - start) / start if start != 0.0 else math.nan
        lines.append(f"| {name} | {start:.6g} | {value:.6g} | {se:.3g} | {change:+.2f} % |")
    return "\n".join(lines)


def correlation_table(result: FitResult) -> str:
    header = "| | " + " | ".join(f"({i + 1})" for i in range(len(result.names))) + " |"
    lines = [header, "|---" * (len(result.names) + 1) + "|"]
    for i, name in enumerate(result.names):
        lines.append(f"| ({i + 1}) {name} | " + " | ".join(f"{c:+.3f}" for c in result.correlation[i]) + " |")
    return "\n".join(lines)


def overlay_document(
    changed: dict[str, Any], result: FitResult, rig_file: Path, bags: list[str], flat: dict[str, Any]
) -> str:
    """The overlay YAML: a ROS 2 parameter file holding only the fitted `plant.params` entries.

    It is a second `--params-file` for `ros2 run` (later files win), the block to paste into a
    copied rig file, and its header lists the same values as `pam-run --set` options.
    """
    sets = " ".join(f"--set {shlex.quote(f'{key}={json.dumps(value)}')}" for key, value in flat.items())  # pastes
    header = [
        "# Written by `pam-identify fit`: fitted plant parameters (a ROS 2 parameter file overlay).",
        f"# rig file: {rig_file}",
        f"# bags: {', '.join(bags)}",
        "# fitted value +- standard error:",
        *(
            f"#   {n} = {v:.8g} +- {se:.3g}"
            for n, v, se in zip(result.names, result.values, result.standard_errors, strict=True)
        ),
        f"# pam-run {shlex.quote(str(rig_file))} {sets}",
    ]
    body = yaml.safe_dump({"/**": {"ros__parameters": {"plant": {"params": changed}}}}, sort_keys=False)
    return "\n".join(header) + "\n" + body


def flat_overrides(changed: dict[str, Any], prefix: str = "plant.params") -> dict[str, Any]:
    """`--set` keys and values of an overlay (tables whole)."""
    flat: dict[str, Any] = {}
    for key, value in changed.items():
        if isinstance(value, dict):
            flat.update(flat_overrides(value, f"{prefix}.{key}"))
        else:
            flat[f"{prefix}.{key}"] = value
    return flat
