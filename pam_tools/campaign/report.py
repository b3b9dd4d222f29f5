"""Summary markdown and plots of a campaign's results table."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def _stats(values: list[float]) -> tuple[float, float, float]:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan, math.nan
    return float(np.median(finite)), float(np.percentile(finite, 95)), max(finite)


def _badness(row: dict[str, Any], metric: str) -> tuple[int, float]:
    """Errors first, then unstable runs, then the largest metric."""
    value = row[metric]
    return (2 if row["status"] == "error" else 1 if row["unstable"] else 0, value if math.isfinite(value) else math.inf)


def _worst(rows: list[dict[str, Any]], metric: str) -> dict[str, Any]:
    return max(rows, key=lambda r: _badness(r, metric))


def worst_runs(rows: list[dict[str, Any]], n: int, metric: str = "rmse") -> list[dict[str, Any]]:
    """The `n` worst runs (errors first, then unstable, then by metric)."""
    return sorted(rows, key=lambda r: _badness(r, metric), reverse=True)[:n]


def _group(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> dict[tuple[str, ...], list[dict[str, Any]]]:
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[tuple(str(row[k]) for k in keys)].append(row)
    return groups


def _fmt(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.4g}"


def table(rows: list[dict[str, Any]], keys: tuple[str, ...], metric: str = "rmse") -> list[str]:
    """Markdown rows: per group median / p95 / worst metric, violations, unstable, errors, worst run."""
    head = [
        *keys,
        "runs",
        f"median {metric}",
        f"p95 {metric}",
        f"worst {metric}",
        "runs with violations",
        "unstable",
        "errors",
        "worst run",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for group, members in _group(rows, keys).items():
        median, p95, worst = _stats([r[metric] for r in members])
        lines.append(
            "| "
            + " | ".join(
                [
                    *group,
                    str(len(members)),
                    _fmt(median),
                    _fmt(p95),
                    _fmt(worst),
                    str(sum(r["violations"] > 0 for r in members)),
                    str(sum(bool(r["unstable"]) for r in members)),
                    str(sum(r["status"] == "error" for r in members)),
                    f"`{_worst(members, metric)['run_id']}`",
                ]
            )
            + " |"
        )
    return lines


def pivot(rows: list[dict[str, Any]], metric: str = "rmse") -> list[str]:
    """Markdown: one row per rig/controller, one column per case; cell = median (worst) metric,
    with the runs that went unstable, had violations or raised, out of the case's runs."""
    cases = list(dict.fromkeys(r["case"] for r in rows))
    lines = ["| rig | controller | " + " | ".join(cases) + " |", "|---|---|" + "---|" * len(cases)]
    for (rig, controller), members in _group(rows, ("rig", "controller")).items():
        cells = []
        for case in cases:
            runs = [r for r in members if r["case"] == case]
            if not runs:
                cells.append("")
                continue
            median, _, worst = _stats([r[metric] for r in runs])
            notes = [
                f"{n}/{len(runs)} {label}"
                for label, n in (
                    ("unstable", sum(bool(r["unstable"]) for r in runs)),
                    ("with violations", sum(r["violations"] > 0 for r in runs)),
                    ("raised", sum(r["status"] == "error" for r in runs)),
                )
                if n
            ]
            text = _fmt(median) if len(runs) == 1 else f"{_fmt(median)} ({_fmt(worst)})"
            cells.append(text + (f"; {', '.join(notes)}" if notes else ""))
        lines.append(f"| {rig} | {controller} | " + " | ".join(cells) + " |")
    return lines


def summary_markdown(
    name: str, description: str, rows: list[dict[str, Any]], campaign_file: str, engine: str, wall_s: float
) -> str:
    """summary.md: per rig and controller, then per case; the failures with their errors."""
    lines = [
        f"# Campaign {name} (simulation)",
        "",
        description,
        "",
        f"{len(rows)} runs; engine: {engine}; wall time {wall_s:.1f} s. Results: `results.csv`. "
        f"Reproduce one run (and record its bag): "
        f"`pam-campaign rerun {campaign_file} <run id> --out DIR`.",
        "",
        "RMSE in the main output's SI unit (m or rad; N for the cylinder). Violations: ticks with the "
        "output outside rig.limits.output_min/max plus the laws' own constraint violations; unstable: "
        "non-finite, or outside that range in the last 10 % of the run.",
        "",
        "## Per rig and controller",
        "",
        *table(rows, ("rig", "controller")),
        "",
        "## Per case: median RMSE (worst)",
        "",
        *pivot(rows),
        "",
        "## Per case, in full",
        "",
        *table(rows, ("rig", "controller", "case")),
        "",
    ]
    failed = [r for r in rows if r["status"] == "error"]
    if failed:
        lines += ["## Runs that raised", "", "| run | error |", "|---|---|"]
        lines += [f"| `{r['run_id']}` | {r['error']} |" for r in failed[:50]]
        lines.append("")
    return "\n".join(lines)


def plot_boxes(rows: list[dict[str, Any]], path: Path, metric: str = "rmse") -> None:
    """Box plot of the metric per rig/controller (finite values; log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _group(rows, ("rig", "controller"))
    labels = [f"{rig}\n{controller}" for rig, controller in groups]
    data = [[r[metric] for r in members if math.isfinite(r[metric])] or [math.nan] for members in groups.values()]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(labels)), 4.5))
    ax.boxplot(data, tick_labels=labels)
    ax.set_yscale("log")
    ax.set_ylabel(f"{metric} (SI unit of the rig's output)")
    ax.set_title(f"{metric} per controller (simulation)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_sensitivity(rows: list[dict[str, Any]], path: Path, metric: str = "rmse") -> bool:
    """Metric vs perturbation x, one line per key perturbed alone (one panel per rig/controller)."""
    single = [r for r in rows if len(json.loads(r["factors"])) == 1 and math.isfinite(r[metric])]
    if not single:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _group(single, ("rig", "controller"))
    fig, axes = plt.subplots(len(groups), 1, figsize=(8, 3.2 * len(groups)), squeeze=False)
    for ax, ((rig, controller), members) in zip(axes[:, 0], groups.items(), strict=True):
        lines: dict[str, list[tuple[float, float]]] = defaultdict(list)
        for row in members:
            ((key, x),) = json.loads(row["factors"]).items()
            lines[key.removeprefix("plant.")].append((x, row[metric]))
        for key, points in sorted(lines.items()):
            xs, ys = zip(*sorted(points), strict=True)
            ax.plot(xs, ys, "o-", label=key, lw=1)
        ax.set_title(f"{rig} / {controller}")
        ax.set_xlabel("perturbation x")
        ax.set_ylabel(metric)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
