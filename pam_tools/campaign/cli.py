"""`pam-campaign`: many in-process runs (rigs x laws x scenarios x perturbed plants) on Dask.

    pam-campaign run <campaign.yaml> --out DIR [--resume] [--record N] [--workers N | --scheduler URL] [--chunk N]
    pam-campaign tune <campaign.yaml> --out DIR [--trials N]
    pam-campaign rerun <campaign.yaml> <run id> --out DIR
    pam-campaign summary <campaign.yaml> --out DIR

`run` expands the campaign file to runs, executes them (a LocalCluster of one worker
process per core by default; `--scheduler tcp://host:8786` for an existing cluster;
`--engine inprocess` for debugging), and writes DIR/results.csv, summary.md, rmse_box.png
and sensitivity.png; `--record N` re-runs the N worst runs with a full MCAP bag each
(DIR/record/<n>_<run>/, the `pam-run` layout). `tune` searches the gains named in
`campaign.tune` with optuna. `rerun` reproduces one row, bag included. `summary` rewrites
summary.md and the plots from DIR/results.csv.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pam_control.compiled import kernel_choice
from pam_interfaces.config import ConfigError
from pam_tools.campaign.engine import make_engine
from pam_tools.campaign.expand import RunSpec, expand
from pam_tools.campaign.report import plot_boxes, plot_sensitivity, summary_markdown, worst_runs
from pam_tools.campaign.run import execute_batch, failed_row, spec_row
from pam_tools.campaign.schema import Campaign, load_campaign
from pam_tools.campaign.table import TableWriter, read_table, write_sorted


class Progress:
    """Runs done / total, failures and ETA: one updating line on a terminal, else a line per 10 s."""

    def __init__(self, total: int, done: int, label: str) -> None:
        self.total, self.done, self.label = total, done, label
        self.started = time.monotonic()
        self.new = 0
        self.failed = self.unstable = 0
        self.tty = sys.stderr.isatty()
        self._last_line = 0.0

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.failed += row["status"] == "error"
        self.unstable += bool(row["unstable"])
        now = time.monotonic()
        if self.tty or now - self._last_line >= 10.0 or self.done == self.total:
            self._last_line = now
            self.show(now)

    def show(self, now: float) -> None:
        elapsed = now - self.started
        eta = elapsed / self.new * (self.total - self.done) if self.new else float("nan")
        text = (
            f"{self.label}: runs {self.done}/{self.total}  failures {self.failed}  unstable {self.unstable}  "
            f"elapsed {elapsed:.0f} s  ETA {eta:.0f} s"
        )
        sys.stderr.write(f"\r{text} " if self.tty else f"{text}\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


def warm_up(campaign: Campaign, runs: Sequence[RunSpec]) -> None:
    """Build each (rig, controller) law once here, so cached artefacts (CFTOC tables) exist before
    parallel workers look for them; a law that fails here fails again in its rows."""
    from pam_control.laws import build_law
    from pam_interfaces.rig import rig_section

    for rig, controller in sorted({(r.rig, r.controller) for r in runs}):
        params = campaign.rig_parameters[rig]
        try:
            build_law(rig_section(params), params, controller)
        except Exception:  # its rows will carry the error
            continue


def batches(runs: list[RunSpec], workers: int, chunk: int = 0) -> list[list[RunSpec]]:
    """Runs grouped into tasks: `chunk` runs each, or (0) enough tasks for 4 per worker, at most
    16 runs a task. One task per short run would spend more in the scheduler than in the run."""
    size = chunk or max(1, min(16, math.ceil(len(runs) / (4 * max(workers, 1)))))
    return [runs[i : i + size] for i in range(0, len(runs), size)]


def run_campaign(
    campaign: Campaign,
    out: Path,
    engine: Any,
    resume: bool = False,
    record: int = 0,
    progress: bool = True,
    chunk: int = 0,
) -> list[dict[str, Any]]:
    """Execute every run not yet in DIR/results.csv; write table, summary, plots; the rows."""
    runs = expand(campaign)
    table_path = out / "results.csv"
    if table_path.exists() and not resume:
        raise ConfigError("--out", f"{out} already holds results.csv; add --resume or choose another directory")
    out.mkdir(parents=True, exist_ok=True)
    wanted = {r.run_id: r.digest() for r in runs}
    kept = [row for row in read_table(table_path) if wanted.get(row["run_id"]) == row["digest"]] if resume else []
    done_ids = {row["run_id"] for row in kept}
    pending = [r for r in runs if r.run_id not in done_ids]
    warm_up(campaign, pending)
    writer = TableWriter(table_path, kept)
    rows = list(kept)
    meter = Progress(len(runs), len(kept), campaign.config.name)
    started = time.monotonic()
    try:
        futures = {}
        for batch in batches(pending, engine.workers, chunk):
            params = {rig: campaign.rig_parameters[rig] for rig in {run.rig for run in batch}}
            futures[engine.submit(execute_batch, batch, params)] = batch
        for future in engine.as_completed(futures):
            batch = futures[future]
            try:
                finished = future.result()
            except Exception as error:  # a worker lost more often than the retries allow
                finished = [{**spec_row(run), **failed_row(error)} for run in batch]
            for row in finished:
                writer.append(row)
                rows.append(row)
                if progress:
                    meter.update(row)
    finally:
        writer.close()
        if progress:
            meter.close()
    write_sorted(table_path, rows, [r.run_id for r in runs])
    (out / "engine.json").write_text(json.dumps({"engine": engine.name, "wall_s": time.monotonic() - started}))
    rows = write_report(campaign, out)
    by_id = {r.run_id: r for r in runs}
    for n, row in enumerate(worst_runs(rows, record)):
        from pam_tools.campaign.record import record_run

        run = by_id[row["run_id"]]
        record_run(
            run, campaign.rig_parameters[run.rig], out / "record" / f"{n}_{_slug(run.run_id)}", str(campaign.path)
        )
    return rows


def write_report(campaign: Campaign, out: Path) -> list[dict[str, Any]]:
    """summary.md, rmse_box.png and sensitivity.png from DIR/results.csv; the rows."""
    rows = read_table(out / "results.csv")
    info = json.loads((out / "engine.json").read_text()) if (out / "engine.json").exists() else {}
    config = campaign.config
    text = summary_markdown(
        config.name,
        config.description,
        rows,
        str(campaign.path),
        info.get("engine", "-"),
        info.get("wall_s", float("nan")),
    )
    (out / "summary.md").write_text(text)
    plot_boxes(rows, out / "rmse_box.png")
    plot_sensitivity(rows, out / "sensitivity.png")
    return rows


def _slug(run_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", run_id)


def find_run(campaign: Campaign, run_id: str) -> RunSpec:
    for run in expand(campaign):
        if run.run_id == run_id:
            return run
    raise ConfigError("run id", f"{run_id!r} is not a run of {campaign.path}")


def build_parser() -> argparse.ArgumentParser:
    """pam-campaign's command line (the docs' reference lists it from here)."""
    parser = argparse.ArgumentParser(
        prog="pam-campaign",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "tune"):
        sub = commands.add_parser(name, help=f"{name} a campaign")
        sub.add_argument("campaign", type=Path, help="campaign YAML, e.g. config/campaigns/robustness.yaml")
        sub.add_argument("--out", type=Path, required=True, help="output directory")
        sub.add_argument(
            "--engine",
            choices=("dask", "inprocess"),
            default="dask",
            help="dask (default) or inprocess (sequential, here: tests, debugging)",
        )
        sub.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
        sub.add_argument("--workers", type=int, help="LocalCluster worker processes (default: one per core)")
        sub.add_argument("--quiet", action="store_true", help="no progress lines")
    commands.choices["run"].add_argument(
        "--chunk",
        type=int,
        default=0,
        metavar="N",
        help="runs per Dask task (default: about 4 tasks per worker, <= 16)",
    )
    commands.choices["run"].add_argument("--resume", action="store_true", help="skip runs already in results.csv")
    commands.choices["run"].add_argument(
        "--record", type=int, default=0, metavar="N", help="keep full MCAP bags of the N worst runs"
    )
    commands.choices["tune"].add_argument("--trials", type=int, help="override campaign.tune.trials")
    summary = commands.add_parser("summary", help="rewrite summary.md and the plots from DIR/results.csv")
    summary.add_argument("campaign", type=Path, help="the campaign file (YAML) the results came from")
    summary.add_argument("--out", type=Path, required=True, help="the campaign's output directory")
    rerun = commands.add_parser("rerun", help="re-run one row of a campaign, with its bag")
    rerun.add_argument("campaign", type=Path, help="the campaign file (YAML) the row came from")
    rerun.add_argument("run_id", help="the row's run_id (results.csv, summary.md)")
    rerun.add_argument("--out", type=Path, required=True, help="the re-run's run directory (its bag and metrics)")
    return parser


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    for option in ("workers", "record", "trials", "chunk"):
        value = getattr(args, option, None)
        low = 0 if option in ("record", "chunk") else 1
        if value is not None and value < low:
            parser.error(f"--{option} must be >= {low}, got {value}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        kernel_choice()  # a misspelt PAM_KERNEL here, not as an error row of every run
        campaign = load_campaign(args.campaign)
        if args.command == "summary":
            if not (args.out / "results.csv").exists():
                raise ConfigError("--out", f"{args.out} holds no results.csv")
            write_report(campaign, args.out)
            print(args.out / "summary.md")
            return 0
        if args.command == "rerun":
            from pam_tools.campaign.record import record_run

            run = find_run(campaign, args.run_id)
            row = record_run(run, campaign.rig_parameters[run.rig], args.out, str(args.campaign))
            print(json.dumps({k: row[k] for k in ("status", "rmse", "violations", "unstable")}))
            return 0
        runs = expand(campaign)  # validates the perturbations before any worker starts
        if args.command == "tune" and campaign.config.tune is None:
            raise ConfigError("campaign.tune", "required for pam-campaign tune")
    except ConfigError as err:
        print(f"pam-campaign: {err}", file=sys.stderr)
        return 2
    try:
        engine = make_engine(args.engine, args.scheduler, args.workers)
    except (OSError, TimeoutError) as err:
        print(f"pam-campaign: --scheduler {args.scheduler}: cannot connect ({err})", file=sys.stderr)
        return 2
    try:
        if not args.quiet:
            print(f"pam-campaign: {len(runs)} runs of {campaign.config.name} on {engine.name}", file=sys.stderr)
        if args.command == "tune":
            from pam_tools.campaign.tune import tune

            best = tune(campaign, args.out, engine, trials=args.trials, progress=not args.quiet)
            print(best)
            return 0
        rows = run_campaign(
            campaign, args.out, engine, args.resume, args.record, progress=not args.quiet, chunk=args.chunk
        )
    except ConfigError as err:
        print(f"pam-campaign: {err}", file=sys.stderr)
        return 2
    finally:
        engine.close()
    errors = sum(r["status"] == "error" for r in rows)
    print(f"{len(rows)} runs ({errors} raised); {args.out / 'results.csv'}, {args.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
