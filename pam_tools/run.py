"""`pam-run`: start the node graph of one rig as separate processes, run it, summarise it.

    pam-run <rig.yaml> --controller <name> --scenario <name> --duration <s> --out <dir>

Validates the whole rig YAML first (nothing starts on a bad file), starts recorder,
regulator, reference, controller and plant_sim, shows progress on a terminal, stops
everything in order when the plant completes, then reads the bag back and prints the
metrics; the bag, logs, metrics.json/.md and plot.png stay in <dir>.
"""

from __future__ import annotations

import argparse
import ctypes
import errno
import fcntl
import json
import math
import os
import random
import re
import signal
import stat
import subprocess
import sys
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from pam_interfaces import topics
from pam_interfaces.config import ConfigError, check_ros_parameters, load_yaml_text, read_parameter_text
from pam_interfaces.rig import RigConfig, read_rig_file, rig_section
from pam_tools.cli import NUMBER, OneLineParser, positive_number
from pam_tools.executables import CONTROLLER_MODULE, CONTROLLERS, NODES, PLANT_EXECUTABLES, PLANTS
from pam_tools.live_view import live_port

STOP_ORDER = ("plant", "controller", "reference", "regulator", "live", "recorder")

# Bounds on the work one run may ask for, checked before anything starts (issue 13 item 8).
# 1e8 ticks: 11.6 days at 100 Hz, 2.8 h at 10 kHz. 1000 integration steps per control period:
# the shipped rigs use 2-20; more would be a typo (1e-9 for 1e-3), not a model.
MAX_TICKS = 100_000_000
MAX_STEPS_PER_PERIOD = 1000
LOCK_NAME = ".pam-run.lock"


@dataclass
class Process:
    role: str
    name: str
    popen: subprocess.Popen[bytes]
    log: Path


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
        lines.append(f"      controllers: {', '.join(sorted(params.get('controllers', {})))}"
                     f"  (default {rig.defaults.controller})")
        lines.append(f"      scenarios:   {', '.join(sorted(params.get('scenarios', {})))}"
                     f"  (default {rig.defaults.scenario}, {rig.defaults.duration_s:g} s)")
    lines.append("--controller names a `controllers` block of the rig; its `law` picks the control law.")
    lines.append("controller executables for ros2 run: " + ", ".join(f"{k} ({v})" for k, v in CONTROLLERS.items()))
    return "\n".join(lines)


# Fast DDS on Linux: domains above 232 give UDP ports above 65535 (a multi-line RTPS error after
# start-up, every node dying); a negative one was passed on as it was.
MAX_DOMAIN_ID = 232
ROLE_NAME = re.compile(r"[a-z][a-z0-9_]{0,62}")


def domain_id(text: str) -> int:
    """argparse type of --domain-id: an integer 0-232."""
    if not re.fullmatch(r"\d{1,3}", text.strip()) or int(text) > MAX_DOMAIN_ID:
        raise argparse.ArgumentTypeError(f"expected an integer 0-{MAX_DOMAIN_ID}, got {text!r}")
    return int(text)


def check_run_names(controller: str, standby: list[str], switches: list[str], wait_for: list[str]) -> None:
    """--standby, --switch and --wait-for refused before anything starts when a node would choke on them.

    A standby equal to the controller (or twice) started two nodes of one name; `NAME@nan`,
    `NAME@-5`, `NAME@` reached the regulator's schedule; a role such as `y` was written
    unquoted into run_params.yaml and read as a boolean by rcl (every node died).
    """
    started = [controller, *standby]
    if len(set(started)) != len(started):
        raise ConfigError("--standby", f"{','.join(standby)!r}: each controller once, and not the active one "
                          f"({controller!r}); two nodes would share a name")
    for request in switches:
        target, at, when = request.partition("@")
        if target not in started:
            raise ConfigError("--switch", f"{request!r} names {target!r}, which is not started (add it to --standby)")
        if at and not (NUMBER.match(when.strip()) and math.isfinite(float(when)) and float(when) >= 0):
            raise ConfigError("--switch", f"{request!r}: the time after @ must be a finite number of seconds >= 0")
    for role in wait_for:
        if not ROLE_NAME.fullmatch(role) or role in ("y", "n"):
            raise ConfigError("--wait-for", f"{role!r} is not a role name (lower-case letters, digits, _; "
                              "starting with a letter; not y or n)")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = OneLineParser(
        prog="pam-run", description=__doc__.split("\n\n")[0], epilog=describe_known(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rig", type=Path, help="rig YAML (a ROS 2 parameter file), e.g. config/single_pam.yaml")
    parser.add_argument("--controller", help="controller block of the rig YAML (default: rig.defaults.controller)")
    parser.add_argument("--scenario", help="scenario block of the rig YAML (default: rig.defaults.scenario)")
    parser.add_argument("--duration", type=positive_number, help="simulated seconds (default: rig.defaults.duration_s)")
    parser.add_argument("--out", type=Path, help="run directory (default: runs/<timestamp>_<rig>_<controller>)")
    parser.add_argument("--standby", default="", help="more controller blocks to run in hot standby, comma-separated")
    parser.add_argument("--switch", action="append", default=[], metavar="NAME@T",
                        help="switch the regulator to controller NAME at sim time T s (repeatable)")
    parser.add_argument("--fallback", default="", help="controller that takes over if the active one goes stale")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override rig.timing.mode")
    parser.add_argument("--plant", choices=tuple(PLANTS), default="sim",
                        help="sim (plant_sim) or daq (plant_daq: the rig's `daq` section, NI-DAQmx or fake)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                        help="override one rig parameter, e.g. plant.params.disturbance_amplitude=0.3")
    parser.add_argument("--domain-id", type=domain_id,
                        help="ROS_DOMAIN_ID 0-232 (default: $ROS_DOMAIN_ID or a random one)")
    parser.add_argument("--compression", choices=("none", "zstd", "lz4"), default="zstd", help="MCAP chunks")
    parser.add_argument("--quiet", action="store_true", help="no progress line, no summary table")
    parser.add_argument("--external-controllers", action="store_true",
                        help="start no controller: they run elsewhere (another host, `ros2 run pam_rigs <law>` "
                             "with this run's <out>/run_params.yaml); the plant waits for them")
    parser.add_argument("--group", default="", metavar="ROLES",
                        help="run these roles as nodes of one process (rig_host), e.g. plant,regulator,reference")
    parser.add_argument("--wait-for", default="", metavar="ROLES",
                        help="hold the first tick until nodes of these roles said graph_ready too (an operator "
                             "tool, a fault injector), comma-separated")
    parser.add_argument("--transport", choices=tuple(TRANSPORTS), default="udp",
                        help="Fast DDS transport of the run's nodes: udp (default: a killed node cannot silence "
                             "the others) or shm (shared memory + UDP, faster)")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run plant, regulator and controllers under SCHED_FIFO priority N (1-99, via chrt; "
                             "needs CAP_SYS_NICE): timers and messages of the loop preempt everything else")
    parser.add_argument("--live", type=live_port, nargs="?", const=8765, metavar="PORT",
                        help="also serve the run to Foxglove (pam-live) on ws://127.0.0.1:PORT (default 8765); "
                             "it reads the topics a client watches, from the first tick after start-up")
    parser.add_argument("--keep-going", action="store_true",
                        help="a controller that dies is reported, the run goes on (the regulator fails safe)")
    return parser.parse_args(argv)


def validate(params: dict[str, Any], controllers: list[str], scenario: str) -> RigConfig:
    """Build every part once in-process, so a bad YAML fails before any process starts."""
    from pam_control.laws import build_law
    from pam_control.reference import load_scenario
    from pam_sim.plant import Plant

    rig = rig_section(params)
    steps = round(rig.timing.period_s / rig.timing.integration_step_s)
    if steps > MAX_STEPS_PER_PERIOD:
        raise ConfigError("rig.timing.integration_step_s", f"{rig.timing.integration_step_s:g} s is {steps} steps "
                          f"per control period; at most {MAX_STEPS_PER_PERIOD}")
    Plant(params.get("plant"), rig.timing.period_s, rig.timing.integration_step_s)
    for controller in controllers:
        build_law(rig, params, controller)
    load_scenario(params, scenario, len(rig.outputs))
    return rig


def git_describe() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


# Fast DDS transports per --transport. Shared memory is faster (about 10 % more lockstep periods
# per second here) but a SIGKILLed process can leave other subscribers of the same topics receiving
# nothing more (eProsima/Fast-DDS issue #5469; seen once here: the recorder went deaf when the
# controller was killed), so the nodes of a run talk over UDP unless asked otherwise.
TRANSPORTS = {"udp": "UDPv4", "shm": "DEFAULT"}


def ros_environment(domain_id: int | None, transport: str = "udp") -> dict[str, str]:
    env = dict(os.environ)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = TRANSPORTS[transport]
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in env:
        env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


class RosParamDumper(yaml.SafeDumper):
    """safe_dump, but `y`/`n` quoted: PyYAML writes them plain, rcl's parser reads them as booleans."""


def _represent_str(dumper: yaml.SafeDumper, value: str) -> yaml.Node:
    style = "'" if value in ("y", "Y", "n", "N") else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


RosParamDumper.add_representer(str, _represent_str)


class RunError(Exception):
    """The run cannot go on (a full disk, a directory that cannot be written): one line, exit 1."""


_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def die_with_parent(parent_pid: int) -> typing.Callable[[], None]:
    """preexec_fn of every node: its own process group, and SIGTERM when pam-run dies.

    The process group keeps a terminal's Ctrl-C away from the nodes (pam-run stops them in
    order); PR_SET_PDEATHSIG makes the kernel send SIGTERM to the node when pam-run dies, even
    by SIGKILL, so no node outlives its run (SIGTERM: the nodes close cleanly, the DAQ node
    writes its safe outputs). It survives the exec of chrt and python. If pam-run died before
    the prctl took effect, the node ends itself at once.
    """

    def preexec() -> None:
        os.setpgid(0, 0)
        if _LIBC is not None:
            _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


def start(role: str, name: str, module: str, ros_args: list[str], env: dict[str, str], logs: Path,
          module_args: tuple[str, ...] = (), prefix: tuple[str, ...] = ()) -> Process:
    log = logs / f"{name}.log"
    try:
        handle = log.open("wb")
    except OSError as err:
        raise RunError(f"cannot write {log}: {err.strerror}") from None
    cmd = [*prefix, sys.executable, "-m", module, *module_args, "--ros-args", *ros_args]
    popen = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL,
                             preexec_fn=die_with_parent(os.getpid()))  # noqa: PLW1509 (async-signal-safe calls only)
    handle.close()
    return Process(role, name, popen, log)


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


def claim_run_directory(out: Path) -> int:
    """Create `out` and lock it for this run (one writer); returns the lock's file descriptor.

    The lock (`flock` on `<out>/.pam-run.lock`, held until pam-run exits, released by the kernel
    even on SIGKILL) is taken before the "already holds a bag" check, so of two pam-run started
    together on one directory exactly one runs and the other refuses without touching it.
    """
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        # O_NOFOLLOW: a `.pam-run.lock` symlink planted in a shared runs directory would have made
        # the ftruncate + write below destroy the file it points to
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise ConfigError("--out", f"{out / LOCK_NAME} is a symbolic link; not writing through it") from None
        raise ConfigError("--out", f"cannot write to {out}: {err.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ConfigError("--out", f"{out / LOCK_NAME} is not a regular file")
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise ConfigError("--out", f"{out} is in use by another pam-run; choose another directory") from None
        raise ConfigError("--out", f"cannot lock {out}: {err.strerror}") from None
    if (out / "bag").exists():
        os.close(fd)
        raise ConfigError("--out", f"{out} already holds a bag; choose another directory")
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError as err:
        os.close(fd)
        raise RunError(f"cannot write to {out}: {err.strerror}") from None
    return fd


def names(csv: str) -> list[str]:
    """The entries of a comma-separated option, empty ones dropped."""
    return [name for name in csv.split(",") if name]


def realtime_prefix(priority: int) -> tuple[str, ...]:
    """`chrt --fifo N` for the loop's processes, checked once here (a clear error, not a dead node)."""
    if priority == 0:
        return ()
    if not 1 <= priority <= 99:
        raise ConfigError("--rt-priority", f"must be 1-99 (SCHED_FIFO), got {priority}")
    prefix = ("chrt", "--fifo", str(priority))
    try:
        probe = subprocess.run([*prefix, "true"], capture_output=True, text=True, timeout=5, check=False)
    except OSError as err:
        raise ConfigError("--rt-priority", f"chrt not usable: {err}") from err
    if probe.returncode != 0:
        raise ConfigError("--rt-priority", f"SCHED_FIFO not permitted here: {probe.stderr.strip()}")
    return prefix


def tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def report_failure(process: Process) -> None:
    """A node that failed: its own `error:` line if it wrote one (one line), else its last log lines."""
    errors = [line for line in tail(process.log, 200).splitlines() if line.startswith("error:")]
    code = process.popen.returncode
    if errors:
        print(f"pam-run: {process.name} exited with code {code}: {errors[-1][len('error:'):].strip()} "
              f"(log: {process.log})", file=sys.stderr)
    else:
        print(f"pam-run: {process.name} exited with code {code}; last log lines:\n{tail(process.log)}",
              file=sys.stderr)


def stop(process: Process, timeout_s: float = 10.0) -> None:
    if process.popen.poll() is None:
        process.popen.send_signal(signal.SIGINT)
        try:
            process.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.popen.kill()
            process.popen.wait()


class Progress:
    """Simulated time of the total and real-time factor, read from /clock, on a terminal."""

    def __init__(self, env: dict[str, str], total_s: float, enabled: bool) -> None:
        self.total_s = total_s
        self.enabled = enabled
        self.sim_s = 0.0
        self.started = time.monotonic()
        self._node = None
        if enabled:
            os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
            import rclpy
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock

            rclpy.init(args=[])
            self._rclpy = rclpy
            self._node = rclpy.create_node("pam_run_progress")
            self._node.create_subscription(Clock, topics.CLOCK, self._on_clock,
                                           QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on_clock(self, msg: Any) -> None:
        self.sim_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def poll(self) -> None:
        if self._node is None:
            return
        self._rclpy.spin_once(self._node, timeout_sec=0.0)
        wall = time.monotonic() - self.started
        rtf = self.sim_s / wall if wall > 0 else 0.0
        sys.stderr.write(f"\r  sim {self.sim_s:7.2f} / {self.total_s:.2f} s   real-time factor {rtf:6.2f}x ")
        sys.stderr.flush()

    def close(self) -> None:
        if self._node is not None:
            sys.stderr.write("\n")
            self._node.destroy_node()
            self._rclpy.shutdown()


def apply_overrides(params: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """`key.path=value` pairs (value read as YAML) applied to the nested parameters; returns them flat."""
    flat = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        value = load_yaml_text(text, f"--set {key}")  # numbers typed as the nodes' ROS 2 parser types them
        check_ros_parameters(value, f"--set {key}")  # [], [1, 2.5], null: what a node would refuse
        node = params
        *parents, leaf = key.split(".")
        for part in parents:
            if not isinstance(node.get(part), dict):
                raise ConfigError(key, "is not a parameter of this rig")
            node = node[part]
        if leaf not in node:
            raise ConfigError(key, "is not a parameter of this rig")
        node[leaf] = value
        flat[key] = value
    return flat


def run_graph(args: argparse.Namespace) -> int:
    params = read_rig_file(args.rig)
    overrides = apply_overrides(params, args.overrides)
    rig = rig_section(params)
    controller = args.controller or rig.defaults.controller
    scenario = args.scenario or rig.defaults.scenario
    duration = args.duration if args.duration is not None else rig.defaults.duration_s
    if not duration > 0:
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    out_problem = unusable_out(args.out)
    if out_problem:
        raise ConfigError("--out", out_problem)
    standby = names(args.standby)
    check_run_names(controller, standby, args.switch, names(args.wait_for))
    group = names(args.group)
    for role in group:
        if role not in NODES or (role == "plant" and args.plant != "sim"):
            raise ConfigError("--group", f"{role!r} cannot be grouped ({', '.join(NODES)}; the plant only with sim)")
    ticks = duration * rig.timing.control_rate_hz
    if round(ticks) < 1:  # a run of 0 periods "completed" with exit 0 and metrics of nothing
        raise ConfigError("--duration", f"{duration:g} s is less than one control period "
                          f"({1 / rig.timing.control_rate_hz:g} s at {rig.timing.control_rate_hz:g} Hz)")
    if ticks > MAX_TICKS:
        raise ConfigError("--duration", f"{duration:g} s at {rig.timing.control_rate_hz:g} Hz is {ticks:.3g} ticks; "
                          f"at most {MAX_TICKS:.0e} per run")
    rt = realtime_prefix(args.rt_priority)
    rig = validate(params, [controller, *standby], scenario)
    mode = args.mode or rig.timing.mode
    out = args.out or Path("runs") / f"{time.strftime('%Y%m%d_%H%M%S')}_{rig.name}_{controller}"
    lock = claim_run_directory(out)
    try:
        return run_locked(args, params, overrides, rig, controller, standby, scenario, duration, group, rt, mode,
                          out)
    finally:
        os.close(lock)


def write_text(path: Path, text: str) -> None:
    """A run file, or one RunError line (a full disk, a directory gone read-only)."""
    try:
        path.write_text(text)
    except OSError as err:
        raise RunError(f"cannot write {path}: {err.strerror}") from None


def run_locked(args: argparse.Namespace, params: dict[str, Any], overrides: dict[str, Any], rig: RigConfig,
               controller: str, standby: list[str], scenario: str, duration: float, group: list[str],
               rt: tuple[str, ...], mode: str, out: Path) -> int:
    """The run itself, in the locked run directory `out`."""
    bag_dir = out / "bag"
    logs = out / "logs"
    try:
        logs.mkdir(exist_ok=True)
    except OSError as err:
        raise RunError(f"cannot write to {out}: {err.strerror}") from None
    env = ros_environment(args.domain_id, args.transport)

    context = {
        "rig_file": str(args.rig), "rig_yaml": read_parameter_text(args.rig), "controller": controller,
        "scenario": scenario, "duration_s": str(duration), "mode": mode, "standby": ",".join(standby),
        "switch_schedule": ",".join(args.switch),
        "seed": str(params.get("plant", {}).get("seed", 0)), "package_version": _version(),
        "git_describe": git_describe(), "wall_start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "ros_domain_id": env["ROS_DOMAIN_ID"], "fastdds_transports": env["FASTDDS_BUILTIN_TRANSPORTS"],
    }
    run_params = {
        "run.duration_s": float(duration), "run.scenario": scenario, "run.context_file": str(out / "context.json"),
        "graph.roles": [*topics.ROLES, *["controller"] * len(standby), *names(args.wait_for)],
        "bag.directory": str(bag_dir), "bag.compression": args.compression,
        "rig.timing.mode": mode, "selector.active": controller, "selector.fallback": args.fallback,
        "selector.standby": standby or [""],
        "selector.schedule": args.switch or [""],
        **overrides,
    }
    write_text(out / "run_params.yaml", yaml.dump({"/**": {"ros__parameters": run_params}}, Dumper=RosParamDumper))
    context["run_parameters_json"] = json.dumps(run_params)
    write_text(out / "context.json", json.dumps(context, indent=2))

    base_args = ["-r", f"__ns:={rig.namespace}", "--params-file", str(args.rig),
                 "--params-file", str(out / "run_params.yaml")]
    sim_time = ["-p", f"use_sim_time:={'true' if mode == 'lockstep' else 'false'}"]
    processes: list[Process] = []
    started = time.monotonic()
    if not args.quiet:
        print(f"pam-run: {rig.name} / {controller} / {scenario}, {duration:g} s {mode}, "
              f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, out {out}", file=sys.stderr)
    progress: Progress | None = None
    try:
        if group:  # one process; it is supervised as the plant when the plant is in it
            processes.append(start("plant" if "plant" in group else group[0], "rig_host", "pam_tools.compose",
                                   base_args + sim_time, env, logs, ("--roles", ",".join(group)), rt))
        for role in ("recorder", "regulator", "reference"):
            if role in group:
                continue
            exe, module = NODES[role]
            processes.append(start(role, exe, module, base_args + sim_time, env, logs,
                                   prefix=rt if role == "regulator" else ()))
        if args.live is not None:
            processes.append(start("live", "pam-live", "pam_tools.live",
                                   [*base_args, "-p", f"live.port:={args.live}"], env, logs))
        for name in () if args.external_controllers else (controller, *standby):
            processes.append(start("controller", name, CONTROLLER_MODULE,
                                   [*base_args, *sim_time, "-r", f"__node:={name}", "-p", f"controller.name:={name}",
                                    "-p", f"controller.result_file:={out / f'{name}_report.yaml'}"], env, logs,
                                   prefix=rt))
        exe, _ = NODES["plant"]
        if "plant" not in group:
            processes.append(start("plant", PLANT_EXECUTABLES.get(args.plant, exe), PLANTS[args.plant], base_args,
                                   env, logs, prefix=rt))
        progress = Progress(env, duration, enabled=not args.quiet and sys.stderr.isatty())  # after the forks
        failure, lost = supervise(processes, progress, args.keep_going)
    finally:
        if progress is not None:
            progress.close()
        for role in STOP_ORDER:
            for process in processes:
                if process.role == role:
                    stop(process)
    if failure is not None:
        report_failure(failure)
        return 1
    recorder = next(p for p in processes if p.role == "recorder")
    if recorder.popen.returncode != 0:
        report_failure(recorder)
        return 1
    wall = time.monotonic() - started
    try:
        code = summarise(bag_dir, out, rig, controller, scenario, wall, args.quiet)
    except OSError as err:
        raise RunError(f"cannot write the report to {out}: {err.strerror}") from None
    return 1 if lost else code


def supervise(processes: list[Process], progress: Progress, keep_going: bool = False
              ) -> tuple[Process | None, list[Process]]:
    """Wait for the plant to complete; (first process that died otherwise, controllers lost)."""
    plant = next(p for p in processes if p.role == "plant")
    lost: list[Process] = []
    while True:
        for process in processes:
            code = process.popen.poll()
            if code is None or process in lost:
                continue
            if process is plant and code == 0:
                return None, lost
            if keep_going and process.role == "controller":
                print(f"pam-run: controller {process.name} exited with code {code}; the run goes on",
                      file=sys.stderr)
                lost.append(process)
                continue
            return process, lost
        progress.poll()
        time.sleep(0.1)


def summarise(bag_dir: Path, out: Path, rig: RigConfig, controller: str, scenario: str, wall_s: float,
              quiet: bool) -> int:
    from pam_tools.bag import iter_counts
    from pam_tools.runs import load_run, run_metrics, write_report

    run = load_run(bag_dir, rig.namespace)
    metrics = run_metrics(run)
    counts = dict(iter_counts(bag_dir))
    metrics["run"] = {"rig": rig.name, "controller": controller, "scenario": scenario,
                      "wall_time_s": wall_s, "sim_time_s": float(run.t_s[-1]),
                      "real_time_factor": float(run.t_s[-1]) / wall_s, "message_counts": counts}
    title = f"{rig.name} / {controller} / {scenario}"
    files = write_report(run, metrics, out, title)
    if not quiet:
        track = metrics["tracking"]
        steps = metrics["steps"]
        settle = [s["settling_time_2pct_s"] for s in steps]
        print(f"\n{title}: {len(run.t_s)} ticks, {sum(counts.values())} messages recorded, "
              f"{wall_s:.1f} s wall ({metrics['run']['real_time_factor']:.2f}x real time)")
        print(f"  RMSE {track['rmse']:.4g}   max error {track['max_abs_error']:.4g}   "
              f"({run.output_name}, SI units)")
        if steps:
            print("  settling 2 % (s): " + ", ".join("not settled" if s is None else f"{s:.2f}" for s in settle)
                  + "   overshoot (%): " + ", ".join(f"{s['overshoot_pct']:.1f}" for s in steps))
        print(f"  bag: {bag_dir}   report: {', '.join(str(f) for f in files)}")
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pam_rigs")
    except PackageNotFoundError:
        return "unknown"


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
