"""`pam-identify`: calibrate a rig's digital twin from recorded bags.

    pam-identify fit <rig.yaml> <bag>... --params plant.params.a,plant.params.b --out fitted.yaml [--validate BAG...]
    pam-identify excite <rig.yaml> --procedure pwa|hysteresis|linearizer --out excite_rig.yaml
    pam-identify pwa <rig.yaml> <bag>          CFTOC paper Eq. 20-23 from recorded steps
    pam-identify hysteresis <rig.yaml> <bag>   fuzzy-ESO paper Eq. 42 from a recorded Eq. 43 excitation
    pam-identify linearizer <rig.yaml> <bag>   ZN paper static linearizer from a recorded staircase

Bad input (rig file, parameter names, a bag without the topic the fit needs, a too-short
bag, parameters the bags cannot tell apart) ends with one line naming it, exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path
from typing import Any, cast

import yaml

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import RigConfig, read_rig_file, rig_section
from pam_sim.models import build_model
from pam_tools.calibrate import parameters as fit_parameters
from pam_tools.calibrate import procedures, report
from pam_tools.calibrate.fit import LOSSES, IdentifiabilityError, Problem, fit
from pam_tools.calibrate.recording import INPUTS, Recording, RecordingError, load_recording


def _load(rig: RigConfig, bag: Path, need: tuple[str, ...], min_ticks: int = 50) -> Recording:
    """One bag for this rig (its outputs, chambers and control period checked)."""
    return load_recording(bag, rig.namespace, rig.outputs, rig.chambers, need, min_ticks, rig.timing.period_s)


def _recordings(rig: RigConfig, bags: list[Path], input_kind: str, n_params: int) -> list[Recording]:
    need = ("applied", "measured") if input_kind == "applied" else ("measured",)
    return [_load(rig, bag, need, max(50, 10 * n_params)) for bag in bags]


def _restart_ticks(rig: RigConfig, seconds: float) -> int:
    if not (math.isfinite(seconds) and seconds >= 0.0):
        raise ConfigError("--restart-every", f"must be >= 0 s, got {seconds}")
    return round(seconds / rig.timing.period_s)


def _check_writable(path: Path, option: str, directory: bool = False) -> None:
    """Refuse, before any work, an output the tool could not write (so nothing is half-written later).

    Probes the nearest existing ancestor with a temporary file (os.access says yes to root everywhere).
    """
    if path.exists() and path.is_dir() != directory:
        raise ConfigError(option, f"{path} exists and is {'not ' if directory else ''}a directory")
    ancestor = path if path.is_dir() else path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError(option, f"cannot write {path}: {ancestor} is not a directory")
    try:
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as err:
        raise ConfigError(option, f"cannot write {path}: {err.strerror} in {ancestor}") from None


def _check_not_an_input(args: argparse.Namespace) -> None:
    """No output may overwrite the rig file, another output, or anything inside a bag directory."""
    rig = Path(args.rig).resolve()
    bags = [Path(b).resolve() for b in (*args.bags, *args.validate)]
    outputs = [("--out", args.out), ("--rig-out", args.rig_out)]
    for option, path in outputs:
        if path is None:
            continue
        target = path.resolve()
        if target == rig:
            raise ConfigError(option, "must not be the rig file itself (write a copy)")
        if any(target == bag or bag in target.parents for bag in bags):
            raise ConfigError(option, f"{path} is inside a bag directory (the bags are inputs)")
    if args.rig_out is not None and args.rig_out.resolve() == args.out.resolve():
        raise ConfigError("--rig-out", "must not be the --out file")


def run_fit(args: argparse.Namespace) -> int:
    _check_writable(args.out, "--out")
    _check_writable(args.report or args.out.with_name(args.out.stem + "_report"), "--report", directory=True)
    if args.rig_out is not None:
        _check_writable(args.rig_out, "--rig-out")
    parameters = read_rig_file(args.rig)
    rig = rig_section(parameters)
    plant_section = cast("dict[str, Any]", parameters.get("plant"))  # build_model refuses a missing one
    schema = type(build_model(plant_section).params)
    names = [n for n in args.params.split(",") if n.strip()]
    if not names:
        raise ConfigError("--params", "names no parameter")
    fit_params = fit_parameters.resolve(names, schema, plant_section["params"])
    recordings = _recordings(rig, args.bags, args.input, len(fit_params))
    if not (math.isfinite(args.f_scale) and args.f_scale > 0.0):
        raise ConfigError("--f-scale", f"must be a positive number, got {args.f_scale}")
    _check_not_an_input(args)
    restart = _restart_ticks(rig, args.restart_every)
    validation = _recordings(rig, args.validate, args.input, len(fit_params))  # refused before anything is written
    problem = Problem(
        rig, plant_section, fit_params, recordings, args.input, args.initial, args.loss, args.f_scale, restart
    )
    result = fit(problem)
    changed = fit_parameters.overlay(fit_params, list(result.values), plant_section["params"])
    flat = report.flat_overrides(changed)
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report.overlay_document(changed, result, args.rig, [str(b) for b in args.bags], flat))
    if args.rig_out:
        _write_fitted_rig(args, fit_params, result.values, out)
    check = dataclasses.replace(problem, recordings=validation) if args.validate else None
    text = _fit_report(args, problem, check, result, out)
    print(text, end="")
    return 0


def _write_fitted_rig(args: argparse.Namespace, fit_params: list[Any], values: Any, out: Path) -> None:
    """--rig-out: the rig file with the fitted values in `plant.params` (its comments are not kept)."""
    document = yaml.safe_load(Path(args.rig).read_text())
    target = document["/**"]["ros__parameters"] if "/**" in document else document
    for parameter, value in zip(fit_params, values, strict=True):
        parameter.set(target["plant"]["params"], float(value))
    args.rig_out.write_text(
        f"# {args.rig} with the parameters fitted by pam-identify (see {out}).\n"
        + yaml.safe_dump(document, sort_keys=False)
    )


def _fit_report(args: argparse.Namespace, problem: Problem, check: Problem | None, result: Any, out: Path) -> str:
    """fit.md (written into the report directory with the plots): parameters, correlation, quality per bag."""
    report_dir = args.report or out.with_name(out.stem + "_report")
    plots = report.plot_bags(problem, result.values, report_dir, "fit")
    recordings = problem.recordings
    sections = [
        f"# pam-identify fit: {problem.rig.name}",
        "",
        f"{len(recordings)} bag(s), {sum(r.ticks for r in recordings)} ticks, input {args.input}, loss "
        f"{args.loss}; {result.evaluations} model evaluations (plus finite differences); {result.message}",
        "",
        report.parameter_table(result),
        "",
        "Correlation:",
        "",
        report.correlation_table(result),
        "",
        "Fit quality (bags used for fitting):",
        "",
        report.quality_table(report.bag_quality(problem, result.values)),
    ]
    if check is not None:
        plots += report.plot_bags(check, result.values, report_dir, "validate")
        sections += [
            "",
            "Validation (bags not used for fitting):",
            "",
            report.quality_table(report.bag_quality(check, result.values)),
        ]
    warnings = [w for r in problem.recordings + (check.recordings if check is not None else []) for w in r.warnings]
    warnings += result.warnings
    if warnings:
        sections += ["", *(f"warning: {w}" for w in warnings)]
    sections += ["", f"overlay: {out}", *(f"plot: {p}" for p in plots)]
    text = "\n".join(sections) + "\n"
    (report_dir / "fit.md").write_text(text)
    return text


def run_excite(args: argparse.Namespace) -> int:
    _check_writable(args.out, "--out")
    parameters = read_rig_file(args.rig)
    document, summary = procedures.excitation_rig(parameters, args.procedure, args.hold, args.points)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        f"# Written by `pam-identify excite {args.rig} --procedure {args.procedure}`: the rig file "
        "with the excitation scenario and the open-loop law added.\n" + yaml.safe_dump(document, sort_keys=False)
    )
    print(f"wrote {args.out}: {summary}")
    print(f"run it: pam-run {args.out}   (on hardware: pam-run {args.out} --plant daq --mode realtime)")
    return 0


def run_pwa(args: argparse.Namespace) -> int:
    parameters = read_rig_file(args.rig)
    rig = rig_section(parameters)
    recording = _load(rig, args.bag, ("applied",))
    tables = procedures.pwa_from_recording(parameters, recording)
    print("        table_pressure_pa: [" + ", ".join(f"{p:.1f}" for p in tables.pop("table_pressure_pa")) + "]")
    for key, values in tables.items():
        print(f"        {key}: [" + ", ".join(f"{v:.1f}" for v in values) + "]")
    return 0


def run_hysteresis(args: argparse.Namespace) -> int:
    if args.out:
        _check_writable(args.out, "--out")
    parameters = read_rig_file(args.rig)
    rig = rig_section(parameters)
    recording = _load(rig, args.bag, ("measured",))
    config, rmse, online = procedures.hysteresis_from_recording(recording)
    print(
        f"direct inverse model (Eq. 42 form) from {args.bag}: k_h = {config.k_h:.4f}, pressure RMSE {rmse:.4f} bar "
        f"(online replay {online:.4f} bar)"
    )
    if args.out:
        procedures.write_hysteresis(args.out, config, args.rig, args.bag, rmse, online)
        print(f"wrote {args.out}")
    return 0


def run_linearizer(args: argparse.Namespace) -> int:
    parameters = read_rig_file(args.rig)
    rig = rig_section(parameters)
    recording = _load(rig, args.bag, ("applied",))
    outputs, pressures = procedures.linearizer_from_recording(recording)
    print("linearizer_output: [" + ", ".join(f"{v:.6g}" for v in outputs) + "]")
    print("linearizer_pressure_pa: [" + ", ".join(f"{p:.1f}" for p in pressures) + "]")
    return 0


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog="pam-identify", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = top.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fit", help="fit plant parameters to bags (nonlinear least squares)")
    f.add_argument("rig", type=Path, help="the rig file whose plant.params are fitted")
    f.add_argument("bags", type=Path, nargs="+", help="rosbag2/MCAP directories (pam-run's <out>/bag)")
    f.add_argument(
        "--params",
        required=True,
        help="comma-separated: plant.params.<name>, <block>.<name>, <table>[i] or a whole <table>",
    )
    f.add_argument("--out", type=Path, required=True, help="the fitted overlay (YAML)")
    f.add_argument("--report", type=Path, help="directory of fit.md and the plots (default: <out stem>_report)")
    f.add_argument(
        "--validate",
        type=Path,
        nargs="+",
        default=[],
        metavar="BAG",
        help="bags not used for fitting: the same quality figures and plots",
    )
    f.add_argument(
        "--input",
        choices=INPUTS,
        default="applied",
        help="what drives the replay: the regulator's applied pressure through the model's regulator "
        "dynamics (default: what the models take), or the measured chamber pressure imposed",
    )
    f.add_argument(
        "--initial",
        choices=("recorded", "rest"),
        default="recorded",
        help="initial state: from the bag's first sample (rest when it is at rest), or the model's rest",
    )
    f.add_argument("--loss", choices=LOSSES, default="linear", help="scipy least_squares loss (robust: soft_l1, ...)")
    f.add_argument(
        "--f-scale",
        type=float,
        default=3.0,
        help="residual (in noise standard deviations) where a robust loss starts to bend (default 3)",
    )
    f.add_argument(
        "--restart-every",
        type=float,
        default=0.0,
        metavar="S",
        help="restart the model from the recorded state every S s (multiple shooting; for runs that are "
        "sensitive to small parameter errors, e.g. the dual-PAM arm); 0 = one simulation per bag (default)",
    )
    f.add_argument(
        "--rig-out",
        type=Path,
        help="also write a copy of the rig file with the fitted values in place (comments are not kept)",
    )
    f.set_defaults(run=run_fit)
    e = sub.add_parser("excite", help="a rig file with the excitation run a paper's procedure needs")
    e.add_argument("rig", type=Path, help="the rig file to excite")
    e.add_argument(
        "--procedure", choices=tuple(procedures.PROCEDURES), required=True, help="the paper's procedure to run"
    )
    e.add_argument("--out", type=Path, required=True, help="the rig file with the excitation scenario (YAML)")
    e.add_argument("--hold", type=float, help="s per pressure level (pwa, linearizer)")
    e.add_argument("--points", type=int, help="pressure levels (pwa, linearizer)")
    e.set_defaults(run=run_excite)
    for name, fn, what in (
        ("pwa", run_pwa, "CFTOC paper Eq. 20-23: S, D per mode from a recorded `excite --procedure pwa` run"),
        ("hysteresis", run_hysteresis, "fuzzy-ESO paper Eq. 42 fit from a recorded Eq. 43 run"),
        ("linearizer", run_linearizer, "ZN paper static linearizer from a recorded staircase"),
    ):
        p = sub.add_parser(name, help=what)
        p.add_argument("rig", type=Path, help="the rig file the run was made with")
        p.add_argument("bag", type=Path, help="the recorded excitation run (pam-run's <out>/bag)")
        if name == "hysteresis":
            p.add_argument("--out", type=Path, help="YAML the fuzzy-ESO law loads")
        p.set_defaults(run=fn)
    return top


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        code = args.run(args)
    except (ConfigError, RecordingError, IdentifiabilityError, procedures.ProcedureError) as err:
        sys.stderr.write(f"pam-identify: {' '.join(str(err).split())}\n")
        code = 2
    except OSError as err:  # an output that became unwritable after the checks
        sys.stderr.write(f"pam-identify: cannot write {err.filename}: {err.strerror}\n")
        code = 2
    raise SystemExit(code)


if __name__ == "__main__":
    main()
