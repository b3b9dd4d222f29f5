"""`pam-run`: start the node graph of one rig as separate processes, run it, summarise it.

    pam-run <rig.yaml> --controller <name> --scenario <name> --duration <s> --out <dir>

Validates the whole rig YAML first (nothing starts on a bad file), starts recorder,
regulator, reference, controller and plant_sim, shows progress on a terminal, stops
everything in order when the plant completes, then reads the bag back and prints the
metrics; the bag, logs, metrics.json/.md and plot.png stay in <dir>.

Long because: half of it is pam-run's option list with its help text (what `pam-run --help`
prints).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.cycle import LOOP_REPORT
from pam_tools.cli import OneLineParser, percent, positive_number
from pam_tools.live.view import live_port
from pam_tools.run.control_share import DEFAULT_MIN_CONTROLLED_PCT, run_controllers
from pam_tools.run.directory import LOCK_NAME, RosParamDumper, RunError, claim_run_directory, write_run_files
from pam_tools.run.executables import CONTROLLERS, GENERIC_CONTROLLER, PLANTS
from pam_tools.run.plan import RunPlan, plan_run, validate
from pam_tools.run.progress import Progress, Verdict, summarise
from pam_tools.run.rate_check import CHECK_SECONDS, LEVERS, RateCheckError, available_cores, measure_pair, predict
from pam_tools.run.supervise import report_failure, run_processes
from pam_tools.run.transport import CHOICES, DEFAULT_TRANSPORT, auto_note, socket_buffer_warning

# The parts of pam-run live in: plan (args -> RunPlan, no process), directory (lock, run files),
# supervise (start, watch, stop the nodes), progress (progress line, summary).
# Names the tests and tools import from here:
__all__ = ["LOCK_NAME", "RosParamDumper", "claim_run_directory", "main", "parse_args", "run_graph", "validate"]


def find_rig_files() -> list[Path]:
    """Rig YAMLs in ./config and in the installed share directory."""
    found: dict[str, Path] = {}
    for base in (Path.cwd() / "config", Path(sys.prefix) / "share" / "pam_rigs" / "config"):
        for path in sorted(base.glob("*.yaml")):
            found.setdefault(path.name, path)
    return list(found.values())


def describe_known() -> str:
    lines = ["rigs (controllers / scenarios they configure):"]
    for path in find_rig_files():
        try:
            params = read_rig_file(path)
            rig = rig_section(params)
        except ConfigError:
            continue
        lines.append(f"  {path}: {rig.description}")
        lines.append(
            f"      controllers: {', '.join(sorted(params.get('controllers', {})))}"
            f"  (default {rig.defaults.controller})"
        )
        lines.append(
            f"      scenarios:   {', '.join(sorted(params.get('scenarios', {})))}"
            f"  (default {rig.defaults.scenario}, {rig.defaults.duration_s:g} s)"
        )
    lines.append("--controller names a `controllers` block of the rig; its `law` picks the control law.")
    lines += describe_registries()
    lines.append(
        f"controller executables for ros2 run: {', '.join(CONTROLLERS)}; "
        f"`{GENERIC_CONTROLLER} --ros-args -p controller.name:=<block>` runs any block"
    )
    return "\n".join(lines)


def describe_registries() -> list[str]:
    """The installed control laws and plant models, this package's and other packages' (those with
    where they come from); a name given twice ends pam-run here with one line."""
    from pam_control.laws import LAWS
    from pam_interfaces.registry import Registry, RegistryError
    from pam_sim.models import MODELS

    def origin(entry: Any) -> str:
        """`  [<distribution> <version>]` for another package's entry, "" for this package's."""
        source = entry.distribution if entry.entry_point else ""
        return f"  [{source}]" if source and source.split()[0].replace("-", "_") != OWN_DISTRIBUTION else ""

    def listed(registry: Registry) -> list[str]:
        entries = registry.entries()
        return [f"  {name}: {summary}{origin(entries[name])}" for name, summary in registry.listing().items()]

    try:
        laws, models = listed(LAWS), listed(MODELS)
    except RegistryError as err:
        print(f"pam-run: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    return ["control laws (`law:` of a controllers block):", *laws, "plant models (`plant.model`):", *models]


# Fast DDS on Linux: domains above 232 give UDP ports above 65535 (a multi-line RTPS error after
# start-up, every node dying); a negative one is refused too.
OWN_DISTRIBUTION = "pam_rigs"  # its entry points (setup.py's) are listed without their origin
MAX_DOMAIN_ID = 232


def domain_id(text: str) -> int:
    """argparse type of --domain-id: an integer 0-232."""
    if not re.fullmatch(r"\d{1,3}", text.strip()) or int(text) > MAX_DOMAIN_ID:
        raise argparse.ArgumentTypeError(f"expected an integer 0-{MAX_DOMAIN_ID}, got {text!r}")
    return int(text)


def run_graph(args: argparse.Namespace) -> int:
    """Plan the run (nothing starts on bad input), check the rate (realtime), lock its directory, run it."""
    plan = plan_run(args)
    buffer_warning = socket_buffer_warning(plan.env)  # UDP alone: can a burst drop datagrams here?
    if buffer_warning:
        print(f"pam-run: {buffer_warning}", file=sys.stderr)
    note = auto_note(args.transport, os.environ)
    if note and not plan.quiet:
        print(f"pam-run: {note}", file=sys.stderr)
    rate_warning = check_rate(plan)
    lock = claim_run_directory(plan.out)
    try:
        return run_locked(plan, rate_warning)
    finally:
        os.close(lock)


def check_rate(plan: RunPlan) -> str | None:
    """Realtime: the bare rclpy pair at the rig's rate, on the run's domain before any node starts.

    Returns the warning printed ('' when the rate is expected to hold; None when the check did
    not run: lockstep, --no-rate-check). A warning never stops the run, unless --require-rate:
    then a ConfigError (exit 2) before anything is made or started. A pair that cannot be
    measured is a warning too (with --require-rate: the same refusal)."""
    if not plan.rate_check:
        return None
    rate = plan.rig.timing.control_rate_hz
    try:
        verdict = predict(measure_pair(rate, CHECK_SECONDS, plan.env), available_cores())
    except RateCheckError as err:
        warning = f"warning: rate {rate:g} Hz not checked: {err}"
    else:
        warning = verdict.warning(untried_levers(plan))
        if not warning:
            if not plan.quiet:
                print(f"pam-run: rate check: {verdict.summary()}", file=sys.stderr)
            return ""
    if plan.require_rate:
        raise ConfigError("--require-rate", warning.removeprefix("warning: ") + "; not started")
    print(f"pam-run: {warning}", file=sys.stderr)
    return warning.removeprefix("warning: ")


def untried_levers(plan: RunPlan) -> list[str]:
    """The rate check's suggestions less what this run already does (SCHED_FIFO, the fused rig side)."""
    in_use = {
        "--layout": plan.layout == "loop",
        "--rt-priority": any(node.prefix for node in plan.nodes),
        "--fused": any("--fused" in node.module_args for node in plan.nodes),
    }
    return [lever for lever in LEVERS if not in_use.get(lever.split()[0], False)]


def run_locked(plan: RunPlan, rate_warning: str | None = None) -> int:
    """The run itself, in the locked run directory: files, nodes, supervision, summary; its exit code."""
    write_run_files(plan)
    started = time.monotonic()
    if not plan.quiet:
        print(
            f"pam-run: {plan.rig.name} / {plan.controller} / {plan.scenario}, {plan.duration_s:g} s {plan.mode}, "
            f"ROS_DOMAIN_ID={plan.domain}, out {plan.out}",
            file=sys.stderr,
        )
    launched_ns = time.time_ns()
    outcome = run_processes(
        plan, lambda: Progress(plan.env, plan.duration_s, enabled=not plan.quiet and sys.stderr.isatty())
    )
    if plan.layout == "loop":
        remove_lifeline(outcome.of_role("plant").popen.pid)
    if outcome.failure is not None:
        report_failure(outcome.failure)
        return 1
    recorder = outcome.of_role(plan.supervised_as("recorder"))  # with --group plant,recorder: the group
    if recorder.popen.returncode != 0:
        report_failure(recorder)
        return 1
    wall = time.monotonic() - started
    try:
        code = summarise(
            plan.bag_dir,
            plan.out,
            plan.rig,
            plan.controller,
            plan.scenario,
            wall,
            plan.quiet,
            plan.mode,
            rate_warning,
            Verdict(
                tuple(run_controllers(plan.controller, plan.standby, plan.switches, plan.fallback)),
                plan.fallback,
                plan.min_controlled_pct,
                launched_ns,
            ),
        )
    except OSError as err:
        raise RunError(f"cannot write the report to {plan.out}: {err.strerror}") from None
    if plan.layout == "loop" and code == 0:
        code = loop_verdict(plan)
    return 1 if outcome.lost else code


def loop_verdict(plan: RunPlan) -> int:
    """A loop run judged on the loop's own count of who drove (`<out>/loop_report.json`) as well: the
    bag's record can hold a stray's pressure/applied under the regulator's name, and a period the loop
    passed over (stalled, skipped) was driven by nobody. 1 (and one line) below the run's bar."""
    try:
        report = json.loads((plan.out / LOOP_REPORT).read_text())
        by_source = {str(k): int(v) for k, v in report["ticks_by_source"].items()}
        periods = int(report["ticks"]) + int(report["skipped_periods"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        print(
            f"pam-run: the loop left no readable {LOOP_REPORT}: its own count of who drove is missing", file=sys.stderr
        )
        return 1
    controllers = set(run_controllers(plan.controller, plan.standby, plan.switches, plan.fallback))
    controlled = sum(n for source, n in by_source.items() if source in controllers)
    share = 100.0 * controlled / periods if periods else 0.0
    if share >= plan.min_controlled_pct:
        return 0
    others = ", ".join(f"{s} {n}" for s, n in sorted(by_source.items()) if s not in controllers)
    print(
        f"pam-run: by the loop's own count the controllers drove {share:.1f} % of its {periods} periods "
        f"({controlled} ticks; {others or 'no other driver'}; {report['skipped_periods']} periods passed over): "
        f"below {plan.min_controlled_pct:g} %",
        file=sys.stderr,
    )
    return 1


def remove_lifeline(loop_pid: int) -> None:
    """The loop's shared-memory lifeline, left behind when its process died (its guard's record of the
    trip is in <out>/guard.json): removed once the run is over."""
    with contextlib.suppress(OSError):
        (Path(tempfile.gettempdir()) / f"pam_loop_{loop_pid}.lifeline").unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        Path(f"/dev/shm/pam_loop_{loop_pid}.lifeline").unlink(missing_ok=True)


def build_parser() -> argparse.ArgumentParser:
    """pam-run's command line (the docs' reference lists it from here)."""
    parser = OneLineParser(
        prog="pam-run",
        description=__doc__.split("\n\n")[0],
        epilog=describe_known(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_what_to_run(parser)
    _add_how_to_run(parser)
    _add_checks(parser)
    return parser


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def _add_what_to_run(parser: argparse.ArgumentParser) -> None:
    """The rig file, the controllers, scenario and duration, the plant and parameter overrides."""
    parser.add_argument("rig", type=Path, help="rig YAML (a ROS 2 parameter file), e.g. config/single_pam.yaml")
    parser.add_argument("--controller", help="controller block of the rig YAML (default: rig.defaults.controller)")
    parser.add_argument("--scenario", help="scenario block of the rig YAML (default: rig.defaults.scenario)")
    parser.add_argument("--duration", type=positive_number, help="simulated seconds (default: rig.defaults.duration_s)")
    parser.add_argument("--out", type=Path, help="run directory (default: runs/<timestamp>_<rig>_<controller>)")
    parser.add_argument("--standby", default="", help="more controller blocks to run in hot standby, comma-separated")
    parser.add_argument(
        "--switch",
        action="append",
        default=[],
        metavar="NAME@T",
        help="switch the regulator to controller NAME at sim time T s (repeatable)",
    )
    parser.add_argument("--fallback", default="", help="controller that takes over if the active one goes stale")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override rig.timing.mode")
    parser.add_argument(
        "--plant",
        choices=tuple(PLANTS),
        default="sim",
        help="sim (plant_sim) or daq (plant_daq: the rig's `daq` section, NI-DAQmx or fake)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="override one rig parameter, e.g. plant.params.disturbance_amplitude=0.3",
    )


def _add_how_to_run(parser: argparse.ArgumentParser) -> None:
    """Where the nodes run and how they talk: domain, recording, layout, processes, transport."""
    parser.add_argument(
        "--domain-id", type=domain_id, help="ROS_DOMAIN_ID 0-232 (default: $ROS_DOMAIN_ID or a random one)"
    )
    parser.add_argument("--compression", choices=("none", "zstd", "lz4"), default="zstd", help="MCAP chunks")
    parser.add_argument("--quiet", action="store_true", help="no progress line, no summary table")
    parser.add_argument(
        "--external-controllers",
        action="store_true",
        help="start no controller: they run elsewhere (another host, `ros2 run pam_rigs <law>` "
        "with this run's <out>/run_params.yaml); the plant waits for them",
    )
    parser.add_argument(
        "--layout",
        choices=("loop", "nodes"),
        help="realtime: loop (default: plant, regulator, reference and controllers in one process, the period "
        "by direct calls, topics published off the loop) or nodes (one process per node, DDS in the period: "
        "the distributed case); lockstep is always nodes",
    )
    parser.add_argument(
        "--stall-limit",
        type=float,
        default=0.0,
        metavar="S",
        help="--layout loop: how long the loop process may go without a tick before its guard ends the run "
        "with the outputs safe (default 0: the rig's stale limit, (stale_periods + 1) periods, plus a grace of "
        "a quarter of it for one late period); a longer one holds the last output that long",
    )
    parser.add_argument(
        "--loop-cpu",
        type=int,
        default=-1,
        metavar="CPU",
        help="--layout loop: run the loop thread on this CPU only (e.g. one kept free of other work, see "
        "docs on realtime lab PCs; default: any)",
    )
    parser.add_argument(
        "--group",
        default="",
        metavar="ROLES",
        help="run these roles as nodes of one process (rig_host), e.g. plant,regulator,reference",
    )
    parser.add_argument(
        "--fused",
        action="store_true",
        help="realtime: plant and regulator in one process, wired by direct calls instead of DDS "
        "(rig_side; with the reference unless --group says otherwise; --plant sim or daq)",
    )
    parser.add_argument(
        "--wait-for",
        default="",
        metavar="ROLES",
        help="hold the first tick until nodes of these roles said graph_ready too (an operator "
        "tool, a fault injector), comma-separated",
    )
    parser.add_argument(
        "--transport",
        choices=CHOICES,
        default=DEFAULT_TRANSPORT,
        help="Fast DDS transport of the run's nodes: udp (UDP alone, on the loopback unless "
        "ROS_AUTOMATIC_DISCOVERY_RANGE says wider), shm (Fast DDS's own: shared memory + UDP) or auto "
        "(default: udp where the kernel allows 4 MiB socket buffers, else shm; said when it takes shm)",
    )


def _add_checks(parser: argparse.ArgumentParser) -> None:
    """Scheduling, the live view, the rate check and what makes a run fail."""
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run plant, regulator and controllers under SCHED_FIFO priority N (2-99, via chrt; "
        "needs CAP_SYS_NICE): timers and messages of the loop preempt everything else; recorder and "
        "reference run at SCHED_FIFO 1, below the loop and above ordinary processes, which cannot starve them "
        "(at 1 kHz on 2 cores, ordinary processes then get little CPU)",
    )
    parser.add_argument(
        "--live",
        type=live_port,
        nargs="?",
        const=8765,
        metavar="PORT",
        help="also serve the run to Foxglove (pam-live) on ws://127.0.0.1:PORT (default 8765); "
        "it reads the topics a client watches, from the first tick after start-up",
    )
    parser.add_argument(
        "--no-rate-check",
        action="store_true",
        help="realtime: skip the start-up check (about 1.5 s: the bare rclpy pair at the rig's rate) that "
        "warns when this machine is expected to miss deadlines",
    )
    parser.add_argument(
        "--require-rate",
        action="store_true",
        help="realtime: exit 2 before anything starts when the rate check predicts missed deadlines",
    )
    parser.add_argument(
        "--min-controlled",
        type=percent,
        default=DEFAULT_MIN_CONTROLLED_PCT,
        metavar="PCT",
        help="exit 1 when the run's controllers (--controller, --standby, --switch targets; not the "
        "--fallback) drove less than PCT %% of the steady-state ticks, the watchdog, held ticks, the fallback "
        f"or an emergency stop the rest (default {DEFAULT_MIN_CONTROLLED_PCT:g}; 0 accepts any run, e.g. "
        "one whose stop is the point)",
    )
    parser.add_argument(
        "--keep-going",
        action="store_true",
        help="a controller that dies is reported, the run goes on (the regulator fails safe)",
    )


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops the graph in order, as Ctrl-C
    try:
        code = run_graph(args)
    except ConfigError as err:
        print(f"pam-run: error: {err}", file=sys.stderr)
        code = 2
    except RunError as err:
        print(f"pam-run: error: {err}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        print("pam-run: interrupted", file=sys.stderr)
        code = 130
    raise SystemExit(code)


if __name__ == "__main__":
    main()
