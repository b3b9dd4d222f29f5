"""A recorded run as arrays, its metrics and its plot: what `pam-run` prints and leaves behind."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import messages, topics
from pam_interfaces.display_units import PRESSURE, display_unit
from pam_tools.bags.bag import read_topics
from pam_tools.bags.metrics import summary


@dataclass
class RecordedRun:
    """The main signals of a bag, aligned on the plant ticks (header stamps, s)."""

    t_s: np.ndarray
    output: np.ndarray  # main output (first state channel)
    velocity: np.ndarray  # its measured rate
    reference: np.ndarray  # its reference, matched by stamp
    setpoint_pa: np.ndarray  # per chamber
    applied_pa: np.ndarray  # per chamber
    pressure_pa: np.ndarray  # per chamber, measured
    output_name: str
    chambers: list[str]
    wrong_length: int = 0  # pressure messages left out: effort not one value per chamber (a stray's)


class Aligned:
    """Messages of one topic looked up by stamp: exact in lockstep, latest-at-or-before in realtime."""

    def __init__(self, series_messages: list[Any]) -> None:
        pairs = sorted(((messages.stamp_ns(m.header.stamp), m) for m in series_messages), key=lambda p: p[0])
        self.stamps = np.array([p[0] for p in pairs], dtype=np.int64)
        self.items = [p[1] for p in pairs]

    def at(self, stamp: int) -> Any | None:
        i = int(np.searchsorted(self.stamps, stamp, side="right")) - 1
        return self.items[i] if i >= 0 else None


def load_run(bag: str | Path, namespace: str = "/pam") -> RecordedRun:
    """Read a run's bag (ours or `ros2 bag record`'s) and align its topics on the state ticks."""
    names = {
        k: topics.resolve(namespace, k)
        for k in (topics.STATE, topics.REFERENCE, topics.SETPOINT, topics.APPLIED, topics.MEASURED)
    }
    data = read_topics(bag, list(names.values()))
    if names[topics.STATE] not in data:
        raise ValueError(f"bag {bag} has no {names[topics.STATE]} messages")
    states = data[names[topics.STATE]].messages
    recorded = {k: data[names[k]].messages if names[k] in data else [] for k in names}
    chambers = list(recorded[topics.MEASURED][0].name) if recorded[topics.MEASURED] else []
    pressure_topics = (topics.SETPOINT, topics.APPLIED, topics.MEASURED)
    width = len(chambers) or next((len(m.effort) for k in pressure_topics[::-1] for m in recorded[k]), 0)
    # Anyone on the domain can publish a setpoint of the wrong length (the regulator refuses it):
    # it is not a pressure of this rig, so it neither stands for its tick nor breaks the table.
    kept = {k: [m for m in recorded[k] if len(m.effort) == width] for k in pressure_topics}
    wrong_length = sum(len(recorded[k]) - len(kept[k]) for k in pressure_topics)
    refs = Aligned(recorded[topics.REFERENCE])
    sets, apps, meas = (Aligned(kept[k]) for k in pressure_topics)
    stamps = [messages.stamp_ns(s.header.stamp) for s in states]
    nan = np.full(width, np.nan)

    def effort(table: Aligned, stamp: int) -> np.ndarray:
        msg = table.at(stamp)
        return np.asarray(msg.effort, dtype=float) if msg is not None else nan

    def reference(stamp: int) -> float:
        msg = refs.at(stamp)
        return float(msg.points[0].positions[0]) if msg is not None else np.nan

    return RecordedRun(
        t_s=(np.array(stamps) - stamps[0]) / messages.NS_PER_S,
        output=np.array([s.position[0] for s in states]),
        velocity=np.array([s.velocity[0] if len(s.velocity) else np.nan for s in states]),
        reference=np.array([reference(k) for k in stamps]),
        setpoint_pa=np.array([effort(sets, k) for k in stamps]),
        applied_pa=np.array([effort(apps, k) for k in stamps]),
        pressure_pa=np.array([effort(meas, k) for k in stamps]),
        output_name=str(states[0].name[0]),
        chambers=chambers,
        wrong_length=wrong_length,
    )


def run_metrics(run: RecordedRun) -> dict[str, Any]:
    """Tracking and step metrics of the main output, over ticks that have a reference."""
    ok = np.isfinite(run.reference)
    return summary(run.t_s[ok], run.output[ok], run.reference[ok])


def write_report(run: RecordedRun, metrics: dict[str, Any], directory: Path, title: str) -> list[Path]:
    """metrics.json, metrics.md and plot.png next to the bag; returns the files written."""
    directory.mkdir(parents=True, exist_ok=True)
    files = [directory / "metrics.json", directory / "metrics.md", directory / "plot.png"]
    files[0].write_text(json.dumps(metrics, indent=2))
    files[1].write_text(metrics_markdown(metrics, title, run.output_name))
    plot_run(run, files[2], title)
    return files


def metrics_markdown(metrics: dict[str, Any], title: str, output_name: str) -> str:
    """The metrics as tables in the plot's units (`display_units`: mm, deg, N), each column labelled.
    metrics.json keeps them in SI (m, rad, N)."""
    unit = display_unit(output_name)
    u = unit.unit
    iae_unit = f"{u} s" if unit.kind != "unknown" else "as recorded, times s"
    track = metrics["tracking"]
    lines = [
        f"# {title}",
        "",
        f"Tracking of `{output_name}` in {u} (metrics.json: the same in SI).",
        "",
        f"| RMSE ({u}) | max abs error ({u}) | mean abs error ({u}) | IAE ({iae_unit}) |",
        "|---|---|---|---|",
        "| "
        + " | ".join(f"{unit.show(track[k]):.6g}" for k in ("rmse", "max_abs_error", "mean_abs_error", "iae"))
        + " |",
        "",
    ]
    control = metrics.get("control")
    if control:
        drivers = control["ticks_by_driver"]
        delay = control["startup_delay_s"]
        lines += [
            "| controlled (%) | steady-state ticks | watchdog | held | emergency stop | fallback "
            f"| start-up delay ({control['startup_clock']} s) |",
            "|---|---|---|---|---|---|---|",
            f"| {control['controlled_pct']:.2f} | {control['steady_state_ticks']} | {drivers['watchdog']} "
            f"| {drivers['held']} | {drivers['emergency_stop']} | {drivers['fallback']} "
            f"| {'never controlled' if delay is None else f'{delay:.3f}'} |",
            "",
        ]
    steps = metrics["steps"]
    if steps:
        lines += [
            f"| step at (s) | from ({u}) | to ({u}) | rise (s) | settling 2 % (s) | settling 5 % (s) "
            f"| overshoot (%) | steady-state error ({u}) | steady-state error (%) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for s in steps:
            cells = [
                _fmt(s["start_s"]),
                _fmt(unit.show(s["initial"])),
                _fmt(unit.show(s["target"])),
                *(_fmt(s[k]) for k in ("rise_time_s", "settling_time_2pct_s", "settling_time_5pct_s", "overshoot_pct")),
                _fmt(unit.show(s["steady_state_error"])),
                _fmt(s["steady_state_error_pct"]),
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fmt(value: object) -> str:
    if value is None:
        return "not settled"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def plot_run(run: RecordedRun, path: Path, title: str) -> None:
    """Reference vs measured, error, and pressures over time (PNG), in the rig's units (mm, deg, N, bar)."""
    import matplotlib.pyplot as plt

    fig = run_figure(run, title)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_figure(run: RecordedRun, title: str) -> Any:
    """The figure of `plot_run` (a matplotlib Figure; the caller closes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = display_unit(run.output_name)
    fig = plt.figure(figsize=(12, 8))
    grid = fig.add_gridspec(3, 2, width_ratios=(3, 1))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    phase = fig.add_subplot(grid[:, 1])
    phase.plot(unit.show(run.output), unit.show(run.velocity), lw=0.8)
    phase.set_xlabel(f"{run.output_name} ({unit.unit})")
    phase.set_ylabel(f"rate ({unit.rate_unit})")
    phase.set_title("phase portrait")
    phase.grid(True, alpha=0.3)
    axes[0].plot(run.t_s, unit.show(run.reference), "k--", label="reference")
    axes[0].plot(run.t_s, unit.show(run.output), label="measured")
    axes[0].set_ylabel(f"{run.output_name} ({unit.unit})")
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[1].plot(run.t_s, unit.show(run.reference - run.output))
    axes[1].set_ylabel(f"error ({unit.unit})")
    for i, name in enumerate(run.chambers):
        axes[2].plot(run.t_s, PRESSURE.show(run.setpoint_pa[:, i]), label=f"{name} setpoint")
        axes[2].plot(run.t_s, PRESSURE.show(run.pressure_pa[:, i]), label=f"{name} measured")
    axes[2].set_ylabel(f"pressure ({PRESSURE.unit})")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="best")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def dataframes(bag: str | Path, wanted: list[str] | None = None) -> dict[str, Any]:
    """One pandas DataFrame per topic (index: log time in s), message fields flattened to columns.

    Array fields become one column per element, named `field[i]` or `field.name` when the
    message carries names (JointState: `position.contraction`). Needs pandas (notebook use).
    """
    import pandas as pd

    frames = {}
    for topic, series in read_topics(bag, wanted).items():
        rows = [_flatten_message(m) for m in series.messages]
        frames[topic] = pd.DataFrame(rows, index=pd.Index(np.asarray(series.times_ns) / 1e9, name="t_s"))
    return frames


def _flatten_message(msg: object, prefix: str = "") -> dict[str, object]:
    row: dict[str, object] = {}
    names = list(getattr(msg, "name", []) or getattr(msg, "joint_names", []) or [])
    for field in getattr(msg, "__dataclass_fields__", {}):
        if field.startswith("__"):  # rosbags' __msgtype__
            continue
        value = getattr(msg, field)
        key = f"{prefix}{field}"
        if hasattr(value, "__dataclass_fields__"):
            row.update(_flatten_message(value, f"{key}."))
        elif isinstance(value, np.ndarray) or (
            isinstance(value, list)
            and value
            and not isinstance(value[0], str)
            and not hasattr(value[0], "__dataclass_fields__")
        ):
            labels = names if len(names) == len(value) else [str(i) for i in range(len(value))]
            row.update({f"{key}.{label}": float(v) for label, v in zip(labels, value, strict=True)})
        elif isinstance(value, (int, float, str, bool)):
            row[key] = value
    return row
