"""`pam-analyze`: metrics, a comparison table and plots for one or more recorded runs.

    pam-analyze runs/a/bag runs/b/bag [--out report/]

Per run: tracking metrics (RMSE, max and mean absolute error, IAE) and step metrics (rise,
settling at 2 % and 5 %, overshoot, steady-state error), pressure statistics (mean, max
rate, control effort = integral of p^2), loop timing (period jitter p99, deadline misses
beyond 1.5 periods, worst compute time from /diagnostics), who drove the steady-state ticks (the
run's controllers' share, ticks of the watchdog, held, emergency stop and fallback, and the start-up
delay, as pam-run's summary: `pam_tools.run.control_share`), constraint counters (regulator
clips and slew limits, a law's own violations), and a plot with the phase portrait. Over
all runs: `comparison.md` and `comparison.csv`. Works on any
rosbag2/MCAP with the contract's topics (ours, `ros2 bag record -s mcap`, rosbags' Writer).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces.units import PA_PER_BAR
from pam_tools.bags.runs import load_run, plot_run, run_metrics
from pam_tools.cli import OneLineParser
from pam_tools.run.control_share import context_controllers, read_control_share
from pam_tools.run.progress import read_loop_timing

COLUMNS = (
    "run",
    "controller",
    "rmse",
    "max_abs_error",
    "iae",
    "mean_settling_2pct_s",
    "max_overshoot_pct",
    "mean_pressure_bar",
    "max_pressure_rate_bar_s",
    "control_effort_bar2_s",
    "period_jitter_p99_ms",
    "deadline_misses",
    "controlled_pct",
    "steady_state_ticks",
    "watchdog_ticks",
    "held_ticks",
    "emergency_stop_ticks",
    "fallback_ticks",
    "startup_delay_s",
    "compute_us_max",
    "regulator_clipped",
    "regulator_slew_limited",
    "law_violations",
)


def diagnostics_summary(bag: Path) -> dict[str, float]:
    """Loop timing and constraint counters from /diagnostics: the worst of each over the run."""
    from pam_tools.bags.bag import read_topics

    data = read_topics(bag, ["/diagnostics"]).get("/diagnostics")
    summary = {
        "compute_us_max": float("nan"),
        "regulator_clipped": 0.0,
        "regulator_slew_limited": 0.0,
        "law_violations": 0.0,
    }
    if data is None:
        return summary
    for array in data.messages:
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if "compute_us_max" in values:
                current = float(values["compute_us_max"])
                summary["compute_us_max"] = (
                    current if np.isnan(summary["compute_us_max"]) else max(summary["compute_us_max"], current)
                )
            for key, target in (("clipped", "regulator_clipped"), ("slew_limited", "regulator_slew_limited")):
                if status.name == "regulator" and key in values:
                    summary[target] = max(summary[target], float(values[key]))
            violations = sum(float(v) for k, v in values.items() if k.startswith("law.violations"))
            summary["law_violations"] = max(summary["law_violations"], violations)
    return summary


def control_summary(bag: Path, namespace: str, context: dict[str, Any]) -> dict[str, float]:
    """Who drove the steady-state ticks, by pam-run's rule (`pam_tools.run.control_share`): the run's controllers
    and fallback from its recorded context (without one: every controller name counts), the realtime rule
    where the context says realtime; the start-up delay on the bag's log times (NaN: never controlled)."""
    controllers, fallback = context_controllers(context)
    share = read_control_share(bag, namespace, controllers, fallback, realtime=context.get("mode") == "realtime")
    delay = share.startup_delay_s
    return {
        "controlled_pct": share.controlled_pct,
        "steady_state_ticks": float(share.ticks),
        **{f"{driver}_ticks": float(share.counts[driver]) for driver in ("watchdog", "held", "emergency_stop")},
        "fallback_ticks": float(share.counts["fallback"]),
        "startup_delay_s": float("nan") if delay is None else delay,
    }


def rig_period_s(context: dict[str, Any]) -> float | None:
    """The run's control period from its recorded rig parameters (after `--set`), None where not recorded."""
    try:
        recorded = context["rig_parameters_json"]  # the rig node parameters, {"rig": {...}, ...}
        rate = float(recorded["rig"]["timing"]["control_rate_hz"])
    except (KeyError, TypeError, ValueError):
        return None
    return 1.0 / rate if math.isfinite(rate) and rate > 0 else None


def summarize(bag: Path, namespace: str) -> dict[str, Any]:
    from pam_tools.bags.bag import bag_context

    run = load_run(bag, namespace)
    metrics = run_metrics(run)
    context = bag_context(bag) if (bag / "metadata.yaml").exists() else {}
    steps = metrics["steps"]
    settling = [s["settling_time_2pct_s"] for s in steps if s["settling_time_2pct_s"] is not None]
    dt = np.diff(run.t_s)
    rates = np.abs(np.diff(run.applied_pa, axis=0)) / dt[:, None] / PA_PER_BAR if len(dt) else np.zeros((0, 1))
    period = float(np.median(dt)) if len(dt) else float("nan")
    jitter = np.abs(dt - period) * 1e3 if len(dt) else np.zeros(1)
    effort = float(np.nansum(((run.applied_pa[1:] / PA_PER_BAR) ** 2).sum(axis=1) * dt)) if len(dt) else 0.0
    return {
        "run": str(bag),
        "controller": context.get("controller", "?"),
        **metrics["tracking"],
        "control_effort_bar2_s": effort,
        "period_jitter_p99_ms": float(np.percentile(jitter, 99)),
        # pam-run's rule (`progress.loop_timing`): the plant's count where it covers the bag, else the gaps
        # between recorded states (which also count what the recorder lost); at the recorded rate (the median
        # interval of a run that missed most periods is not its period: 1329 misses against the plant's 4372)
        "deadline_misses": float(read_loop_timing(bag, namespace, rig_period_s(context) or period).missed)
        if len(dt)
        else 0.0,
        **diagnostics_summary(bag),
        **control_summary(bag, namespace, context),
        "mean_settling_2pct_s": float(np.mean(settling)) if settling else float("nan"),
        "max_overshoot_pct": max((s["overshoot_pct"] for s in steps), default=float("nan")),
        "mean_pressure_bar": float(np.nanmean(run.applied_pa) / PA_PER_BAR),
        "max_pressure_rate_bar_s": float(np.nanmax(rates)) if rates.size else float("nan"),
        "_run": run,
    }


def check_inputs(bags: list[Path], out: Path) -> None:
    """Every bag complete and readable, `out` a writable directory: else one line, exit 2, nothing written."""
    from pam_tools.bags.tools import BagError, verify_bag

    try:
        for bag in bags:
            verify_bag(bag)
        if out.exists() and not out.is_dir():
            raise BagError(f"--out {out} exists and is not a directory")
        out.mkdir(parents=True, exist_ok=True)
    except BagError as err:
        print(f"pam-analyze: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as err:
        print(f"pam-analyze: error: --out {out}: {err.strerror}", file=sys.stderr)
        raise SystemExit(2) from None


def build_parser() -> argparse.ArgumentParser:
    """pam-analyze's command line (the docs' reference lists it from here)."""
    parser = OneLineParser(prog="pam-analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", type=Path, nargs="+", help="rosbag2/MCAP directories (pam-run's <out>/bag)")
    parser.add_argument("--out", type=Path, default=Path("analysis"), help="where tables and plots go")
    parser.add_argument("--namespace", default="/pam", help="the rig's topic namespace in the bags")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    check_inputs(args.bags, args.out)
    rows = []
    for i, bag in enumerate(args.bags, 1):
        print(f"[{i}/{len(args.bags)}] {bag}", file=sys.stderr)
        try:
            row = summarize(bag, args.namespace)
        except Exception as err:  # a verified file can still hold undecodable or odd messages: one line
            detail = " ".join(str(err).split())[:300]
            print(f"pam-analyze: error: {bag}: cannot analyse it: {type(err).__name__}: {detail}", file=sys.stderr)
            raise SystemExit(2) from None
        plot_run(row.pop("_run"), args.out / f"run{i}_{row['controller']}.png", f"{bag} ({row['controller']})")
        rows.append(row)
    with (args.out / "comparison.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    table = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        table.append(
            "| " + " | ".join(f"{row[c]:.4g}" if isinstance(row[c], float) else str(row[c]) for c in COLUMNS) + " |"
        )
    (args.out / "comparison.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
