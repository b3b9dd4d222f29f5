"""What one `pam-run` will do, decided before any process starts: the `RunPlan`.

`plan_run(args)` reads and checks the rig YAML (every part built once in-process, so a bad
file fails before anything starts), applies `--set`, and fixes the run's controllers, timing
mode, domain, run directory, the parameters written to `run_params.yaml` and the command of
every node. It starts no process and writes no file (only `--rt-priority` probes `chrt`), so
the whole plan is unit-tested without DDS; `pam_tools.run.supervise` carries it out.

Long because: every decision pam-run makes before a process starts is here, in the order it is made
(overrides, checks, layout, the node commands), so that one module answers "why did pam-run do that".
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import random
import re
import subprocess
import sys
import time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from pam_interfaces import topics
from pam_interfaces.config import (
    EXECUTOR_ENV,
    ConfigError,
    check_executor,
    check_ros_parameters,
    load_yaml_text,
    read_parameter_text,
)
from pam_interfaces.rig import RigConfig, read_rig_file, rig_section
from pam_tools.cli import NUMBER
from pam_tools.run.control_share import DEFAULT_MIN_CONTROLLED_PCT
from pam_tools.run.executables import CONTROLLER_MODULE, NODES, PLANT_EXECUTABLES, PLANTS
from pam_tools.run.transport import DEFAULT_TRANSPORT, transport_environment

# Bounds on the work one run may ask for, checked before anything starts (issue 13 item 8).
# 1e8 ticks: 11.6 days at 100 Hz, 2.8 h at 10 kHz. 1000 integration steps per control period:
# the shipped rigs use 2-20; more would be a typo (1e-9 for 1e-3), not a model.
MAX_TICKS = 100_000_000
MAX_STEPS_PER_PERIOD = 1000
ROLE_NAME = re.compile(r"[a-z][a-z0-9_]{0,62}")


# How long a node has to end after SIGINT before it is killed, at teardown.
STOP_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class NodeLaunch:
    """One process of the run: what it is supervised as, and the command that starts it."""

    role: str  # supervised as this role (`rig_host` is the plant when it holds the plant)
    name: str  # node / executable name; its log is logs/<name>.log
    module: str  # run as `python -m <module>`
    ros_args: tuple[str, ...]  # after --ros-args
    module_args: tuple[str, ...] = ()  # before --ros-args
    prefix: tuple[str, ...] = ()  # e.g. `chrt --fifo N`

    def command(self, python: str = sys.executable) -> list[str]:
        return [*self.prefix, python, "-m", self.module, *self.module_args, "--ros-args", *self.ros_args]


@dataclass(frozen=True)
class RunPlan:
    """Everything decided before a process starts (see the module docstring)."""

    rig_file: Path
    rig_yaml: str  # the rig file's text, kept in context.json
    rig: RigConfig  # after --set
    overrides: Mapping[str, Any]  # --set, flat `key.path -> value`
    controller: str
    standby: tuple[str, ...]
    fallback: str
    switches: tuple[str, ...]  # --switch NAME@T as given
    wait_for: tuple[str, ...]
    group: tuple[str, ...]  # roles run as nodes of one rig_host process
    scenario: str
    duration_s: float
    mode: str  # lockstep | realtime, after --mode
    plant: str  # sim | daq
    seed: Any  # plant.seed of the rig (0 if none), for context.json
    out: Path
    env: Mapping[str, str]  # the environment of every node (ROS_DOMAIN_ID, transports)
    run_params: Mapping[str, Any]  # written to <out>/run_params.yaml
    nodes: tuple[NodeLaunch, ...]  # in start order
    keep_going: bool
    quiet: bool
    stop_timeout_s: float = STOP_TIMEOUT_S
    layout: str = "nodes"  # loop (realtime: pam_loop's one process) | nodes (one process per node, or --group)
    rate_check: bool = False  # realtime: measure the bare rclpy pair at the rig's rate first (pam_tools.run.rate_check)
    require_rate: bool = False  # ... and refuse to start (exit 2) when it predicts missed deadlines
    min_controlled_pct: float = DEFAULT_MIN_CONTROLLED_PCT  # exit 1 below this share of controlled ticks

    @property
    def domain(self) -> str:
        return self.env["ROS_DOMAIN_ID"]

    @property
    def bag_dir(self) -> Path:
        return self.out / "bag"

    @property
    def logs_dir(self) -> Path:
        return self.out / "logs"

    @property
    def run_params_file(self) -> Path:
        return self.out / "run_params.yaml"

    @property
    def context_file(self) -> Path:
        return self.out / "context.json"

    def nodes_of(self, role: str) -> list[NodeLaunch]:
        return [node for node in self.nodes if node.role == role]

    def supervised_as(self, role: str) -> str:
        """The supervised role of the process that runs `role` (a grouped role runs in the group's)."""
        if role not in self.group:
            return role
        return "plant" if "plant" in self.group else self.group[0]


def names(csv: str) -> list[str]:
    """The entries of a comma-separated option, empty ones dropped."""
    return [name for name in csv.split(",") if name]


def check_run_names(
    controller: str, standby: list[str], switches: list[str], wait_for: list[str], duration_s: float = math.inf
) -> None:
    """--standby, --switch and --wait-for refused before anything starts when a node would choke on them,
    or a switch would fall after the run's end (`duration_s`) and never happen.

    A standby equal to the controller (or twice) started two nodes of one name; `NAME@nan`,
    `NAME@-5`, `NAME@` reached the regulator's schedule; a role such as `y` was written
    unquoted into run_params.yaml and read as a boolean by rcl (every node died).
    """
    started = [controller, *standby]
    if len(set(started)) != len(started):
        raise ConfigError(
            "--standby",
            f"{','.join(standby)!r}: each controller once, and not the active one "
            f"({controller!r}); two nodes would share a name",
        )
    for request in switches:
        target, at, when = request.partition("@")
        if target not in started:
            raise ConfigError("--switch", f"{request!r} names {target!r}, which is not started (add it to --standby)")
        if at and not (NUMBER.match(when.strip()) and math.isfinite(float(when)) and float(when) >= 0):
            raise ConfigError("--switch", f"{request!r}: the time after @ must be a finite number of seconds >= 0")
        if at and float(when) > duration_s:
            raise ConfigError(
                "--switch",
                f"{request!r}: {float(when):g} s is after the run's end (--duration {duration_s:g}), "
                "so it would not happen",
            )
    for role in wait_for:
        if not ROLE_NAME.fullmatch(role) or role in ("y", "n"):
            raise ConfigError(
                "--wait-for",
                f"{role!r} is not a role name (lower-case letters, digits, _; starting with a letter; not y or n)",
            )


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """`--set key.path=value` items as `{key: value}`: each value read as YAML (numbers typed as the
    nodes' ROS 2 parser types them) and refused where a node would refuse it (`[]`, `[1, 2.5]`, null)."""
    overrides = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        value = load_yaml_text(text, f"--set {key}")
        check_ros_parameters(value, f"--set {key}")
        overrides[key] = value
    return overrides


def apply_overrides(
    params: Mapping[str, Any], overrides: Mapping[str, Any], new_keys: Collection[str] = ()
) -> dict[str, Any]:
    """A deep copy of the nested `params` with each dotted `key: value` of `overrides` set (`params`
    stays as it was).

    One rule for `pam-run --set` and a campaign's runs: a key must name a value the rig has (a mapping
    at each part on the way, the last part present), else a ConfigError naming the key. Creating a
    missing key silently is how a typo passes (`plant.params.mass_kgs` would run the rig as it is, in
    a row labelled perturbed), so a run that needs a new key says so: `new_keys` are the keys it may
    create, with the mappings on their way (a campaign's perturbation with a `base`, its noise seed).
    """
    result = copy.deepcopy(dict(params))
    for key, value in overrides.items():
        _parent(result, key, create=key in new_keys)[key.rpartition(".")[2]] = value
    return result


def _parent(params: dict[str, Any], key: str, create: bool) -> dict[str, Any]:
    """The mapping that holds dotted `key`'s last part; with `create`, made where missing."""
    node = params
    *parents, leaf = key.split(".")
    for part in parents:
        if create and part not in node:
            node[part] = {}
        if not isinstance(node.get(part), dict):
            raise ConfigError(key, "is not a parameter of this rig")
        node = node[part]
    if not create and leaf not in node:
        raise ConfigError(key, "is not a parameter of this rig")
    return node


def validate(params: dict[str, Any], controllers: list[str], scenario: str) -> RigConfig:
    """Build every part once in-process, so a bad YAML fails before any process starts."""
    from pam_control.laws import build_law
    from pam_control.reference import load_scenario
    from pam_sim.plant import Plant

    rig = rig_section(params)
    steps = round(rig.timing.period_s / rig.timing.integration_step_s)
    if steps > MAX_STEPS_PER_PERIOD:
        raise ConfigError(
            "rig.timing.integration_step_s",
            f"{rig.timing.integration_step_s:g} s is {steps} steps per control period; at most {MAX_STEPS_PER_PERIOD}",
        )
    plant_section = params.get("plant")  # None: Plant refuses it with one line naming `plant`
    Plant(plant_section, rig.timing.period_s, rig.timing.integration_step_s).check_rig(rig)
    for controller in controllers:
        build_law(rig, params, controller)
    load_scenario(params, scenario, len(rig.outputs))
    return rig


def unusable_out(out: Path | None) -> str:
    """Why `out` cannot be a run directory, by looking only (checked before the slow validation)."""
    if out is None:
        return ""
    if out.exists() and not out.is_dir():
        return f"{out} exists and is not a directory"
    for parent in out.absolute().parents:
        if parent.exists():
            return "" if parent.is_dir() else f"cannot write to {out}: {parent} is not a directory"
    return ""


# The recorder and the reference under `--rt-priority`: SCHED_FIFO at the lowest priority, below the
# loop (which they never delay) and above every ordinary process, which cannot starve them.
# Measured (2-core AMD EPYC, single PAM 1 kHz, FIFO 50, two ordinary processes spinning 95 %
# of a core each, 2 runs each): both at normal priority, the bags held 3270-5650 of 6001 states (the
# recorder fell more than its history of 1000 behind); the recorder at FIFO 1, 6001 of 6001, but 993-2082
# references (the reference node starved: the controllers then ran on a reference up to seconds old); both
# at FIFO 1, 6001 states and 5870-6002 references. At the loop's own priority the reference made the
# loop miss more: 369-397 Hz achieved against 905-916 Hz.
SUPPORT_RT_PRIORITY = 1
SUPPORT_ROLES = ("recorder", "reference")


def realtime_prefix(priority: int) -> tuple[str, ...]:
    """`chrt --fifo N` for the loop's processes, checked once here (a clear error, not a dead node)."""
    if priority == 0:
        return ()
    if not SUPPORT_RT_PRIORITY < priority <= 99:  # 1 would put the loop level with recorder and reference
        raise ConfigError(
            "--rt-priority",
            f"must be {SUPPORT_RT_PRIORITY + 1}-99 (SCHED_FIFO; recorder and reference run at "
            f"{SUPPORT_RT_PRIORITY}, below the loop), got {priority}",
        )
    prefix = _fifo(priority)
    try:
        probe = subprocess.run([*prefix, "true"], capture_output=True, text=True, timeout=5, check=False)
    except OSError as err:
        raise ConfigError("--rt-priority", f"chrt not usable: {err}") from err
    if probe.returncode != 0:
        raise ConfigError("--rt-priority", f"SCHED_FIFO not permitted here: {probe.stderr.strip()}")
    return prefix


def support_prefix(rt: tuple[str, ...]) -> tuple[str, ...]:
    """The `chrt` prefix of SUPPORT_ROLES when the loop runs under `rt` (see SUPPORT_RT_PRIORITY)."""
    return _fifo(SUPPORT_RT_PRIORITY) if rt else ()


def _fifo(priority: int) -> tuple[str, ...]:
    """The command prefix that runs a process under SCHED_FIFO `priority`."""
    return ("chrt", "--fifo", str(priority))


def ros_environment(domain_id: int | None, transport: str = DEFAULT_TRANSPORT) -> dict[str, str]:
    """The nodes' environment: this one, with the run's domain (given, $ROS_DOMAIN_ID or random 1-100)
    and the variables that give them `transport` (pam_tools.run.transport.transport_environment)."""
    env = transport_environment(os.environ, transport)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in env:
        env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def check_ticks(duration: float, control_rate_hz: float) -> None:
    """A run of at least one control period and at most MAX_TICKS."""
    ticks = duration * control_rate_hz
    if round(ticks) < 1:  # a run of 0 periods "completed" with exit 0 and metrics of nothing
        raise ConfigError(
            "--duration",
            f"{duration:g} s is less than one control period ({1 / control_rate_hz:g} s at {control_rate_hz:g} Hz)",
        )
    if ticks > MAX_TICKS:
        raise ConfigError(
            "--duration",
            f"{duration:g} s at {control_rate_hz:g} Hz is {ticks:.3g} ticks; at most {MAX_TICKS:.0e} per run",
        )


def check_group(group: list[str], plant: str) -> None:
    """--group: node roles only, and the plant only as plant_sim (plant_daq is a process of its own,
    except in `--fused`, which passes "sim" here and runs either plant in rig_host)."""
    for role in group:
        if role not in NODES or (role == "plant" and plant != "sim"):
            raise ConfigError("--group", f"{role!r} cannot be grouped ({', '.join(NODES)}; the plant only with sim)")


def plan_run(args: argparse.Namespace) -> RunPlan:
    """The plan of the run `args` (pam-run's parsed options) asks for, or one ConfigError.

    The checks run in this order, cheapest first (a bad --out or name is refused before the
    slow in-process build of every part).
    """
    params, overrides = _parameters(args)
    rig = rig_section(params)
    controller = args.controller or rig.defaults.controller
    scenario = args.scenario or rig.defaults.scenario
    duration = args.duration if args.duration is not None else rig.defaults.duration_s
    standby, wait_for, group = _check_options(args, controller, duration)
    check_ticks(duration, rig.timing.control_rate_hz)
    rt = realtime_prefix(args.rt_priority)
    rig = validate(params, [controller, *standby], scenario)
    mode = args.mode or rig.timing.mode
    layout, stall_limit_s = _check_layout(args, rig, mode, group)
    out = args.out or Path("runs") / f"{time.strftime('%Y%m%d_%H%M%S')}_{rig.name}_{controller}"
    run_params = {
        "run.duration_s": float(duration),
        "run.scenario": scenario,
        "run.context_file": str(out / "context.json"),
        "graph.roles": [*topics.ROLES, *["controller"] * len(standby), *wait_for],
        "bag.directory": str(out / "bag"),
        "bag.compression": args.compression,
        "rig.timing.mode": mode,
        "selector.active": controller,
        "selector.fallback": args.fallback,
        "selector.standby": standby or [""],
        "selector.schedule": args.switch or [""],
        **overrides,
    }
    if layout == "loop":
        nodes = loop_launches(
            rig.namespace,
            args.rig,
            out,
            rt,
            args.rt_priority,
            args.plant,
            args.live,
            getattr(args, "loop_cpu", -1),
            stall_limit_s,
        )
    else:
        controllers = () if args.external_controllers else (controller, *standby)
        nodes = node_launches(
            rig.namespace, args.rig, out, mode, group, rt, args.plant, controllers, args.live, fused=args.fused
        )
    require_rate = mode == "realtime" and getattr(args, "require_rate", False)
    return RunPlan(
        rig_file=args.rig,
        rig_yaml=read_parameter_text(args.rig),
        rig=rig,
        overrides=MappingProxyType(overrides),
        controller=controller,
        standby=tuple(standby),
        fallback=args.fallback,
        switches=tuple(args.switch),
        wait_for=tuple(wait_for),
        group=tuple(group),
        scenario=scenario,
        duration_s=duration,
        mode=mode,
        plant=args.plant,
        seed=params.get("plant", {}).get("seed", 0),
        out=out,
        env=MappingProxyType(ros_environment(args.domain_id, args.transport)),
        run_params=MappingProxyType(run_params),
        nodes=nodes,
        keep_going=args.keep_going,
        quiet=args.quiet,
        layout=layout,
        # the bare rclpy pair predicts a graph with DDS hops in its period; the loop has none; lockstep's
        # rate is not the wall clock's
        rate_check=mode == "realtime" and layout == "nodes" and not getattr(args, "no_rate_check", False),
        require_rate=require_rate,
        min_controlled_pct=getattr(args, "min_controlled", DEFAULT_MIN_CONTROLLED_PCT),
    )


def _parameters(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """The rig file's parameters with `--set` applied, and the `--set` values (flat `key.path: value`)."""
    params = read_rig_file(args.rig)
    if EXECUTOR_ENV in os.environ:  # every node reads it: refused here, not by the first node to start
        check_executor(os.environ[EXECUTOR_ENV], f"${EXECUTOR_ENV}")
    overrides = parse_overrides(args.overrides)
    return apply_overrides(params, overrides), overrides


def _check_options(
    args: argparse.Namespace, controller: str, duration: float
) -> tuple[list[str], list[str], list[str]]:
    """The checks that need no built part: duration, --out, the names, the rate options, --group;
    (standby, wait_for, group)."""
    if not duration > 0:
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    out_problem = unusable_out(args.out)
    if out_problem:
        raise ConfigError("--out", out_problem)
    standby = names(args.standby)
    wait_for = names(args.wait_for)
    check_run_names(controller, standby, args.switch, wait_for, duration)
    if getattr(args, "no_rate_check", False) and getattr(args, "require_rate", False):
        raise ConfigError("--require-rate", "needs the rate check; it cannot go with --no-rate-check")
    group = names(args.group) or (["plant", "regulator", "reference"] if args.fused else [])
    check_group(group, "sim" if args.fused else args.plant)  # --fused runs plant_daq in its group too
    if args.fused and not {"plant", "regulator"} <= set(group):
        raise ConfigError("--fused", f"needs plant and regulator in --group (got {','.join(group)})")
    return standby, wait_for, group


def _check_layout(args: argparse.Namespace, rig: RigConfig, mode: str, group: list[str]) -> tuple[str, float]:
    """The options that depend on the timing mode and the layout; (layout, --stall-limit)."""
    require_rate = getattr(args, "require_rate", False)
    if require_rate and mode != "realtime":  # it would promise a check that cannot run
        raise ConfigError(
            "--require-rate", f"the rate check runs in realtime only (mode {mode}: sim time keeps no rate)"
        )
    if args.fused and mode != "realtime":
        raise ConfigError("--fused", f"plant and regulator are fused in realtime only (mode {mode}); see rig_side")
    layout = choose_layout(getattr(args, "layout", None), mode, group, args.external_controllers)
    stall_limit_s = float(getattr(args, "stall_limit", 0.0))
    stale_limit_s = (rig.watchdog.stale_periods + 1) * rig.timing.period_s
    if stall_limit_s and (layout != "loop" or not stale_limit_s <= stall_limit_s <= 10.0):
        raise ConfigError(
            "--stall-limit",
            f"{stall_limit_s}: the rig's stale limit ({stale_limit_s:g} s) to 10 s, loop layout only",
        )
    loop_cpu = getattr(args, "loop_cpu", -1)
    if loop_cpu != -1 and (layout != "loop" or not 0 <= loop_cpu < (os.cpu_count() or 1)):
        raise ConfigError(
            "--loop-cpu", f"{loop_cpu}: a CPU of this machine (0-{(os.cpu_count() or 1) - 1}), loop layout only"
        )
    if require_rate and layout == "loop":
        raise ConfigError(
            "--require-rate",
            "the rate check predicts a graph with DDS hops in its period; the loop has none (use --layout nodes)",
        )
    return layout, stall_limit_s


LAYOUTS = ("loop", "nodes")


def choose_layout(asked: str | None, mode: str, group: list[str], external_controllers: bool) -> str:
    """`loop` (realtime default: the one-process loop, `pam_loop`) or `nodes` (one process per node, or
    the --group / --fused processes; lockstep always). A layout the other options contradict is refused."""
    if asked is not None and asked not in LAYOUTS:
        raise ConfigError("--layout", f"{asked!r}: one of {', '.join(LAYOUTS)}")
    distributed = bool(group) or external_controllers
    if asked == "loop":
        if mode != "realtime":
            raise ConfigError("--layout", f"the one-process loop runs in realtime only (mode {mode})")
        if distributed:
            why = "--external-controllers" if external_controllers else "--group/--fused"
            raise ConfigError(
                "--layout", f"loop holds every node of the rig in one process; {why} needs --layout nodes"
            )
        return "loop"
    if asked == "nodes" or mode != "realtime" or distributed:
        return "nodes"
    return "loop"


def loop_launches(
    namespace: str,
    rig_file: Path,
    out: Path,
    rt: tuple[str, ...],
    rt_priority: int,
    plant: str,
    live_port: int | None,
    loop_cpu: int = -1,
    stall_limit_s: float = 0.0,
) -> tuple[NodeLaunch, ...]:
    """The processes of a loop run: recorder, live view, and `rig_loop` (plant, regulator, reference and
    every controller), supervised as the plant. Under `--rt-priority N` the loop thread runs at
    SCHED_FIFO N and the rest of its process, like the recorder, at SUPPORT_RT_PRIORITY."""
    base = ("-r", f"__ns:={namespace}", "--params-file", str(rig_file), "--params-file", str(out / "run_params.yaml"))
    wall = ("-p", "use_sim_time:=false")
    support = support_prefix(rt)
    nodes = [NodeLaunch("recorder", NODES["recorder"][0], NODES["recorder"][1], base + wall, prefix=support)]
    if live_port is not None:
        nodes.append(NodeLaunch("live", "pam-live", "pam_tools.live.node", (*base, "-p", f"live.port:={live_port}")))
    loop_params = {
        "loop.rt_priority": rt_priority if rt else 0,
        "loop.cpu": loop_cpu,
        "loop.stall_limit_s": stall_limit_s,
    }
    loop_args: tuple[str, ...] = (*base, *wall, *(arg for k, v in loop_params.items() for arg in ("-p", f"{k}:={v!r}")))
    nodes.append(NodeLaunch("plant", "rig_loop", "pam_loop.process", loop_args, ("--plant", plant), support))
    return tuple(nodes)


def node_launches(
    namespace: str,
    rig_file: Path,
    out: Path,
    mode: str,
    group: list[str],
    rt: tuple[str, ...],
    plant: str,
    controllers: tuple[str, ...],
    live_port: int | None,
    *,
    fused: bool = False,
) -> tuple[NodeLaunch, ...]:
    """The run's processes in start order: rig_host, recorder, regulator, reference, live, controllers, plant.

    Every node reads the rig file, then run_params.yaml; all but the plant use /clock in
    lockstep (the plant publishes it); plant, regulator and controllers run under `rt`, the recorder
    and the reference just above ordinary processes (`support_prefix`).
    """
    base = ("-r", f"__ns:={namespace}", "--params-file", str(rig_file), "--params-file", str(out / "run_params.yaml"))
    sim_time = ("-p", f"use_sim_time:={'true' if mode == 'lockstep' else 'false'}")
    nodes = []
    if group:  # one process; it is supervised as the plant when the plant is in it
        nodes.append(
            NodeLaunch(
                "plant" if "plant" in group else group[0],
                "rig_host",
                "pam_tools.run.compose",
                base + sim_time,
                ("--roles", ",".join(group), *(("--fused", "--plant", plant) if fused else ())),
                rt,
            )
        )
    for role in ("recorder", "regulator", "reference"):
        if role in group:
            continue
        exe, module = NODES[role]
        prefix = support_prefix(rt) if role in SUPPORT_ROLES else rt
        nodes.append(NodeLaunch(role, exe, module, base + sim_time, prefix=prefix))
    if live_port is not None:
        nodes.append(NodeLaunch("live", "pam-live", "pam_tools.live.node", (*base, "-p", f"live.port:={live_port}")))
    for name in controllers:
        nodes.append(
            NodeLaunch(
                "controller",
                name,
                CONTROLLER_MODULE,
                (
                    *base,
                    *sim_time,
                    "-r",
                    f"__node:={name}",
                    "-p",
                    f"controller.name:={name}",
                    "-p",
                    f"controller.result_file:={out / f'{name}_report.yaml'}",
                ),
                prefix=rt,
            )
        )
    if "plant" not in group:
        nodes.append(
            NodeLaunch("plant", PLANT_EXECUTABLES.get(plant, NODES["plant"][0]), PLANTS[plant], base, prefix=rt)
        )
    return tuple(nodes)
