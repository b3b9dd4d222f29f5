"""`pam-analyze`: metrics, a comparison table and plots for one or more recorded runs.

    pam-analyze runs/a/bag runs/b/bag [--out report/]

Per run: tracking metrics (RMSE, max and mean absolute error, IAE) and step metrics (rise,
settling at 2 % and 5 %, overshoot, steady-state error), pressure statistics (mean, max
rate), and a plot. Over all runs: `comparison.md` and `comparison.csv`. Works on any
rosbag2/MCAP with the contract's topics (ours, `ros2 bag record -s mcap`, rosbags' Writer).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from pam_tools.runs import load_run, plot_run, run_metrics

COLUMNS = ("run", "controller", "rmse", "max_abs_error", "iae", "mean_settling_2pct_s", "max_overshoot_pct",
           "mean_pressure_bar", "max_pressure_rate_bar_s")


def summarize(bag: Path, namespace: str) -> dict[str, object]:
    from pam_tools.bag import bag_context

    run = load_run(bag, namespace)
    metrics = run_metrics(run)
    context = bag_context(bag) if (bag / "metadata.yaml").exists() else {}
    steps = metrics["steps"]
    settling = [s["settling_time_2pct_s"] for s in steps if s["settling_time_2pct_s"] is not None]
    dt = np.diff(run.t_s)
    rates = np.abs(np.diff(run.applied_pa, axis=0)) / dt[:, None] / 1e5 if len(dt) else np.zeros((0, 1))
    return {
        "run": str(bag), "controller": context.get("controller", "?"), **metrics["tracking"],
        "mean_settling_2pct_s": float(np.mean(settling)) if settling else float("nan"),
        "max_overshoot_pct": max((s["overshoot_pct"] for s in steps), default=float("nan")),
        "mean_pressure_bar": float(np.nanmean(run.applied_pa) / 1e5),
        "max_pressure_rate_bar_s": float(np.nanmax(rates)) if rates.size else float("nan"),
        "_run": run,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="pam-analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, default=Path("analysis"), help="where tables and plots go")
    parser.add_argument("--namespace", default="/pam")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, bag in enumerate(args.bags, 1):
        print(f"[{i}/{len(args.bags)}] {bag}", file=sys.stderr)
        try:
            row = summarize(bag, args.namespace)
        except (OSError, ValueError) as err:
            print(f"pam-analyze: {bag}: {err}", file=sys.stderr)
            raise SystemExit(2) from None
        plot_run(row.pop("_run"), args.out / f"run{i}_{row['controller']}.png", f"{bag} ({row['controller']})")
        rows.append(row)
    with (args.out / "comparison.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    table = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        table.append("| " + " | ".join(f"{row[c]:.4g}" if isinstance(row[c], float) else str(row[c])
                                        for c in COLUMNS) + " |")
    (args.out / "comparison.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
