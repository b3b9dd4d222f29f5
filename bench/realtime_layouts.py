"""Realtime layouts side by side: the in-process loop, the one-process loop, the node graph, the bare pair.

    .venv/bin/python bench/realtime_layouts.py [--runs 3] [--seconds 8] [--rates 100,500,1000]
        [--cases single_pam@500,single_pam@1000,cylinder_force@1000] [--busy 0,1,2] [--rt-priority 50]
        [--layouts loop,nodes,inprocess,pair] [--domain-id 200]

Cases (`--layouts`):
- `inprocess`: `pam_loop.inprocess.run_inprocess` of the rig for the same simulated seconds, in a
  process of its own (after a 0.1 s warm-up run that loads numba's kernels; the loop run_inprocess
  takes, compiled where the rig has one, is named in the row): CPU per period only, no deadlines;
- `loop`: `pam-run --mode realtime --layout loop` (recorder + rig_loop: the period by direct calls);
- `nodes`: `pam-run --mode realtime --layout nodes` (one process per node, DDS in the period: the
  distributed case); both pam-run with `--no-rate-check` (the pair is a case of its own);
- `pair`: the bare rclpy pair at the rate (`pam_tools.run.rate_check.measure_pair`, EventsExecutor):
  round trip p50 / p99 as its latency, CPU of both processes per ping.

Conditions: each rig and rate (`--cases rig@Hz,...`, else single_pam at each of `--rates`, set by
`--set rig.timing.control_rate_hz=R`), with 0, 1, 2 busy processes beside (`python3 -c "while True:
pass"`, started before each run and killed after it), and with `--rt-priority N` also every pam-run
again under SCHED_FIFO N (the pair and the in-process loop have no FIFO rows). Runs are interleaved:
each round runs every case under every condition once, so a shared machine's load of that minute
falls on all of them alike.

Figures per run:
- missed %: metrics.json `timing.missed_pct` (a state more than 1.5 periods after the one before);
- the controller's share: the `header.frame_id` of every `/pam/pressure/applied` message in the bag
  (who drove that tick: the controller, `watchdog`, `held`, `emergency_stop`, a fallback's name),
  from the first message the controller drove to the end; the others are counted by name (loop: one
  applied pressure per tick; nodes: also the regulator's own, on its watchdog timer, while stale);
- latency p50 / p99: metrics.json `timing.latency_ms_p50/p99` (loop: sample to command inside the
  loop; nodes: sensor stamp to setpoint at the regulator), the pair's round trip;
- CPU per period per process (us): every thread's run time (/proc/<pid>/task/*/schedstat) of each
  process of the run, named by role, from 1 s after the plant's (rig_loop's) "graph ready" to 1 s
  before the end, divided by the plant's states stamped in that window (one per tick);
- pam-run's exit code.
Prints one line per run as it goes (stderr), then (stdout) the machine, the date, the load average
before and after, this command line and one Markdown table row per case and condition: medians
over the runs, min-max of missed %. Figures, not pass/fail: exits 0 unless the bench itself breaks. A run that
fails or times out (killed, with every process it started) is a row with its exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from machine import cpu_model  # bench/: the script's directory, on sys.path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pam_tools.run.plan import ros_environment  # noqa: E402
from pam_tools.run.rate_check import RateCheckError, available_cores, measure_pair, process_cpu_s  # noqa: E402

LAYOUTS = ("inprocess", "loop", "nodes", "pair")
RUN_LAYOUTS = ("loop", "nodes")  # the cases that are pam-run
ROLES = {  # module in a process's command line -> its role
    "pam_loop.process": "rig_loop",
    "pam_sim.plant_node": "plant",
    "pam_hw.daq_node": "plant",
    "pam_control.regulator_node": "regulator",
    "pam_control.reference_node": "reference",
    "pam_control.controller_node": "controller",
    "pam_tools.bags.recorder_node": "recorder",
    "pam_tools.run.compose": "rig_host",
    "pam_tools.live.node": "live",
    "pam_loop.param_host": "param_host",
    "pam_loop.guard": "guard",
}
READY_LOG = {"loop": "rig_loop.log", "nodes": "plant_sim.log"}  # the log that says "graph ready"
MARGIN_S = 1.0  # the CPU window starts this long after "graph ready" and ends this long before the end
START_TIMEOUT_S = 60.0  # from pam-run's start to "graph ready"
END_GRACE_S = 120.0  # after the run's duration (pam-run then writes metrics and a plot), before it is stopped
BUSY = ["python3", "-c", "while True: pass"]
APPLIED_SUFFIX = "/pressure/applied"


@dataclass
class Figures:
    """One run of one case under one condition; NaN where the case has no such figure."""

    exit_code: int | None = None  # None: the case has no exit code (inprocess, pair: the bench's own call)
    missed_pct: float = math.nan
    share_pct: float = math.nan  # applied pressures the controller drove, from its first to the end
    drivers: dict[str, int] = field(default_factory=dict)  # every other driver of those ticks -> count
    steady_applied: int = 0
    first_controller_s: float = math.nan  # its first applied pressure after the first applied one
    latency_p50_ms: float = math.nan
    latency_p99_ms: float = math.nan
    cpu_us: dict[str, float] = field(default_factory=dict)  # role -> us of CPU per period
    note: str = ""


@dataclass(frozen=True)
class Condition:
    rig: str
    rate: float
    busy: int
    fifo: int  # 0: ordinary scheduling; N: pam-run --rt-priority N


# --- processes -------------------------------------------------------------------------------


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (children's children too), from /proc/<pid>/task/*/children."""
    found: list[int] = []
    todo = [pid]
    while todo:
        current = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{current}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                children = Path(f"/proc/{current}/task/{task}/children").read_text().split()
            except OSError:
                continue
            found += map(int, children)
            todo += map(int, children)
    return found


def role_of(pid: int) -> str:
    """The role of a process of the run, from the module its command line runs (else its program's name)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return f"pid {pid}"
    if "-m" in argv[:-1]:
        module = argv[argv.index("-m") + 1]
        return ROLES.get(module, module)
    if argv[0]:
        return Path(argv[0]).name
    try:  # no command line (a process that has just ended): its thread name
        return Path(f"/proc/{pid}/comm").read_text().strip() or f"pid {pid}"
    except OSError:
        return f"pid {pid}"


def run_processes(root: int) -> dict[str, int]:
    """pam-run (`root`) and every process below it, by role (a role twice: `role 2`, `role 3`)."""
    found = {"pam-run": root}
    for pid in descendants(root):
        role = role_of(pid)
        name, n = role, 1
        while name in found:
            n += 1
            name = f"{role} {n}"
        found[name] = pid
    return found


def stop(process: subprocess.Popen[Any], grace_s: float) -> None:
    """End `process` and everything below it: SIGINT (pam-run tears its nodes down), then SIGKILL."""
    below = descendants(process.pid)
    with contextlib.suppress(OSError):
        process.send_signal(signal.SIGINT)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=grace_s)
    for pid in [*below, process.pid]:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    process.wait()


def start_busy(n: int) -> list[subprocess.Popen[Any]]:
    return [subprocess.Popen(BUSY, stdin=subprocess.DEVNULL, text=True) for _ in range(n)]


def stop_busy(busy: list[subprocess.Popen[Any]]) -> None:
    for process in busy:
        process.kill()
    for process in busy:
        process.wait()


def cpu_window(pids: dict[str, int], window_s: float) -> tuple[dict[str, float], int, int]:
    """CPU seconds of each process over the next `window_s` s, and the window's wall-clock edges (ns)."""
    before = {role: process_cpu_s(pid) for role, pid in pids.items()}
    t0_ns = time.time_ns()
    time.sleep(window_s)
    after = {role: process_cpu_s(pid) for role, pid in pids.items()}
    return {role: after[role] - before[role] for role in pids}, t0_ns, time.time_ns()


# --- pam-run ---------------------------------------------------------------------------------


EXTRA_LOOP_ARGS: list[str] = []  # --loop-arg: more pam-run options for the loop layout's runs


def pam_run_command(layout: str, cond: Condition, seconds: float, out: Path, domain: int) -> list[str]:
    command = [sys.executable, "-m", "pam_tools.run.cli", f"config/{cond.rig}.yaml"]  # run in ROOT
    command += ["--mode", "realtime", "--layout", layout, "--duration", f"{seconds:g}", "--out", str(out)]
    command += ["--quiet", "--no-rate-check", "--set", f"rig.timing.control_rate_hz={cond.rate:g}"]
    command += ["--domain-id", str(domain), *(EXTRA_LOOP_ARGS if layout == "loop" else ())]
    if cond.fifo:
        command += ["--rt-priority", str(cond.fifo)]
    return command


def wait_ready(run: subprocess.Popen[Any], log: Path) -> bool:
    """Until `log` says "graph ready" (True), pam-run ends or START_TIMEOUT_S passes (False)."""
    give_up = time.monotonic() + START_TIMEOUT_S
    while run.poll() is None and time.monotonic() < give_up:
        if log.exists() and "graph ready" in log.read_text(errors="replace"):
            return True
        time.sleep(0.05)
    return False


def run_pam(layout: str, cond: Condition, seconds: float, domain: int, ended: Callable[[], None]) -> Figures:
    """One pam-run of `layout` under `cond` (its busy processes already running; `ended()` once it is over)."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory(prefix="realtime_layouts_") as tmp:
        out, errors = Path(tmp) / "run", Path(tmp) / "stderr.txt"
        command = pam_run_command(layout, cond, seconds, out, domain)
        with errors.open("w") as stderr:
            run = subprocess.Popen(
                command, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr
            )
        figures = Figures()
        if not wait_ready(run, out / "logs" / READY_LOG[layout]):
            if run.poll() is None:
                stop(run, 10.0)
                figures.note = f"no graph ready within {START_TIMEOUT_S:g} s: stopped"
            ended()
            figures.exit_code = run.returncode
            figures.note = figures.note or f"no graph ready: {last_line(errors)}"
            return figures
        time.sleep(MARGIN_S)
        pids = run_processes(run.pid)
        cpu_s, t0_ns, t1_ns = cpu_window(pids, seconds - 2 * MARGIN_S)
        try:
            run.wait(timeout=seconds + END_GRACE_S)
        except subprocess.TimeoutExpired:
            stop(run, 10.0)
            figures.note = f"did not end within {seconds + END_GRACE_S:g} s of its duration: stopped"
        ended()
        figures.exit_code = run.returncode
        if run.returncode and not figures.note:
            figures.note = last_line(errors)
        periods = read_run(out, figures, t0_ns, t1_ns) or round(cond.rate * (t1_ns - t0_ns) / 1e9)
        figures.cpu_us = {role: 1e6 * s / periods for role, s in cpu_s.items() if not math.isnan(s)}
    return figures


def last_line(path: Path) -> str:
    lines = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
    return lines[-1][:200] if lines else ""


def read_run(out: Path, figures: Figures, t0_ns: int, t1_ns: int) -> int:
    """metrics.json's timing and the bag's drivers into `figures` (what exists of them); returns the
    plant's states stamped in [t0_ns, t1_ns) (one per tick: the ticks of the CPU window; 0: no bag)."""
    from pam_interfaces.messages import stamp_ns

    controller = ""
    with contextlib.suppress(OSError, ValueError, KeyError):
        metrics = json.loads((out / "metrics.json").read_text())
        timing = metrics["timing"]
        controller = metrics["run"]["controller"]
        figures.missed_pct = float(timing["missed_pct"])
        figures.latency_p50_ms = float(timing["latency_ms_p50"])
        figures.latency_p99_ms = float(timing["latency_ms_p99"])
    if not (out / "bag" / "metadata.yaml").exists():
        return 0
    applied, states = read_bag(out / "bag")
    if controller:
        drivers_of(applied, controller, figures)
    return sum(t0_ns <= stamp_ns(m.header.stamp) < t1_ns for m in states)


def read_bag(bag: Path) -> tuple[list[Any], list[Any]]:
    """The bag's applied pressures and the plant's states (the rig's namespace, whichever it is)."""
    from pam_tools.bags.bag import iter_counts, read_topics

    applied = [name for name, _ in iter_counts(bag) if name.endswith(APPLIED_SUFFIX)]
    states = [name.removesuffix(APPLIED_SUFFIX) + "/state" for name in applied]
    series = read_topics(bag, [*applied, *states])
    return (
        [m for name in applied if name in series for m in series[name].messages],
        [m for name in states if name in series for m in series[name].messages],
    )


def drivers_of(messages: list[Any], controller: str, figures: Figures) -> None:
    """Who drove each applied pressure (`header.frame_id`), from the controller's first to the end."""
    from pam_interfaces.messages import stamp_ns

    ids = [m.header.frame_id for m in messages]
    if controller not in ids:
        figures.share_pct = 0.0
        figures.drivers = dict(Counter(ids))
        figures.steady_applied = len(ids)
        return
    first = ids.index(controller)
    counts = Counter(ids[first:])
    figures.steady_applied = len(ids) - first
    figures.share_pct = 100.0 * counts.pop(controller) / figures.steady_applied
    figures.drivers = dict(counts)
    figures.first_controller_s = (stamp_ns(messages[first].header.stamp) - stamp_ns(messages[0].header.stamp)) / 1e9


# --- the in-process loop and the bare pair ---------------------------------------------------


def inprocess_child(rig: str, rate: float, seconds: float) -> None:
    """In the child process: the in-process loop's CPU over `seconds` simulated, as one JSON line."""
    from pam_interfaces.rig import read_rig_file
    from pam_loop.inprocess import run_inprocess
    from pam_tools.run.plan import apply_overrides, parse_overrides

    params = read_rig_file(ROOT / "config" / f"{rig}.yaml")
    params = apply_overrides(params, parse_overrides([f"rig.timing.control_rate_hz={rate:g}"]))
    defaults = params["rig"]["defaults"]
    run_inprocess(params, defaults["controller"], defaults["scenario"], 0.1)  # warm-up: numba's kernels
    cpu0 = time.process_time()
    result = run_inprocess(params, defaults["controller"], defaults["scenario"], seconds)
    cpu_s = time.process_time() - cpu0
    print(json.dumps({"cpu_s": cpu_s, "ticks": len(result.t_s), "loop": result.loop}))


def run_inprocess_case(cond: Condition, seconds: float) -> Figures:
    command = [sys.executable, str(Path(__file__).resolve()), "--inprocess-child", cond.rig, f"{cond.rate:g}"]
    command += ["--seconds", f"{seconds:g}"]
    figures = Figures()
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=60 + 10 * seconds, check=False)
    except subprocess.TimeoutExpired:  # subprocess.run kills its child
        figures.note = "timed out"
        return figures
    if done.returncode != 0:
        figures.note = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1][:160]
        return figures
    result = json.loads(done.stdout.strip().splitlines()[-1])
    figures.cpu_us = {f"inprocess ({result['loop']} loop)": 1e6 * result["cpu_s"] / result["ticks"]}
    return figures


def run_pair(cond: Condition, seconds: float, domain: int) -> Figures:
    env = {**ros_environment(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    figures = Figures()
    try:
        pair = measure_pair(cond.rate, seconds - 2 * MARGIN_S, env)
    except RateCheckError as err:
        figures.note = str(err)
        return figures
    figures.latency_p50_ms, figures.latency_p99_ms = pair.rtt_p50_ms, pair.rtt_p99_ms
    figures.cpu_us = {"pacer + echo": 1e6 * pair.cpu_per_period_s}
    figures.note = f"{pair.echoed} echoes of {pair.sent} pings"
    return figures


def run_case(layout: str, cond: Condition, seconds: float, domain: int) -> Figures:
    """One run of `layout` under `cond`, with the condition's busy processes beside it."""
    busy = start_busy(cond.busy)
    try:
        if layout == "inprocess":
            return run_inprocess_case(cond, seconds)
        if layout == "pair":
            return run_pair(cond, seconds, domain + 2)
        return run_pam(layout, cond, seconds, domain + RUN_LAYOUTS.index(layout), lambda: stop_busy(busy))
    finally:
        stop_busy(busy)


# --- output ----------------------------------------------------------------------------------


def load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def utc_now() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())


def median(values: list[float]) -> float:
    present = [v for v in values if not math.isnan(v)]
    return statistics.median(present) if present else math.nan


def number(value: float, digits: int = 2) -> str:
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def fifo_label(cond: Condition) -> str:
    return f"FIFO {cond.fifo}" if cond.fifo else "-"


def cpu_text(runs: list[Figures]) -> str:
    roles = list(dict.fromkeys(role for r in runs for role in r.cpu_us))
    if not roles:
        return "-"
    cells = [f"{role} {median([r.cpu_us.get(role, math.nan) for r in runs]):.0f}" for role in roles]
    total = median([sum(r.cpu_us.values()) if r.cpu_us else math.nan for r in runs])
    return ", ".join(cells) + (f"; all {total:.0f}" if len(roles) > 1 else "")


def share_text(runs: list[Figures]) -> str:
    shares = [r.share_pct for r in runs if not math.isnan(r.share_pct)]
    if not shares:
        return "-"
    others = sorted({name for r in runs for name in r.drivers})
    rest = ", ".join(f"{name} {statistics.median(r.drivers.get(name, 0) for r in runs):g}" for name in others)
    ticks = statistics.median(r.steady_applied for r in runs)
    return f"{statistics.median(shares):.2f} (min {min(shares):.2f}) of {ticks:g}" + (f"; {rest}" if rest else "")


def missed_text(runs: list[Figures]) -> str:
    missed = [r.missed_pct for r in runs if not math.isnan(r.missed_pct)]
    if not missed:
        return "-"
    return f"{statistics.median(missed):.2f} ({min(missed):.2f}-{max(missed):.2f})"


def run_line(layout: str, cond: Condition, f: Figures) -> str:
    drivers = ", ".join(f"{k} {v}" for k, v in sorted(f.drivers.items()))
    cpu = ", ".join(f"{role} {us:.0f}" for role, us in f.cpu_us.items())
    parts = [
        f"  {layout} {cond.rig} {cond.rate:g} Hz, busy {cond.busy}, {fifo_label(cond)}:",
        f"exit {f.exit_code}" if f.exit_code is not None else "",
        f"missed {number(f.missed_pct)} %" if not math.isnan(f.missed_pct) else "",
        f"controller {number(f.share_pct)} % of {f.steady_applied} applied" if not math.isnan(f.share_pct) else "",
        f"({drivers})" if drivers else "",
        f"first at {f.first_controller_s:.2f} s" if not math.isnan(f.first_controller_s) else "",
        f"latency {number(f.latency_p50_ms)} / {number(f.latency_p99_ms)} ms",
        f"CPU us/period: {cpu}" if cpu else "",
        f"[{f.note}]" if f.note else "",
        f"load {os.getloadavg()[0]:.2f}",
    ]
    return " ".join(p for p in parts if p)


def table(results: dict[tuple[str, Condition], list[Figures]], conditions: list[Condition], layouts: list[str]) -> None:
    print(
        "| case | rig | rate (Hz) | busy | FIFO | missed % (min-max) | controller's share % (min) of the applied "
        "pressures from its first; other drivers | latency p50 / p99 (ms) | CPU per period per process (us) "
        "| exit codes |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for cond in conditions:
        for layout in layouts:
            runs = results.get((layout, cond))
            if not runs:
                continue
            codes = " ".join(str(r.exit_code) for r in runs) if runs[0].exit_code is not None else "-"
            latency = f"{number(median([r.latency_p50_ms for r in runs]))} / "
            latency += number(median([r.latency_p99_ms for r in runs]))
            print(
                f"| {layout} | {cond.rig} | {cond.rate:g} | {cond.busy} | {fifo_label(cond)} | {missed_text(runs)} | "
                f"{share_text(runs)} | {latency} | {cpu_text(runs)} | {codes} |"
            )


# --- main ------------------------------------------------------------------------------------


def parse_cases(text: str, rates: str) -> list[tuple[str, float]]:
    if not text:
        return [("single_pam", float(r)) for r in rates.split(",")]
    cases = []
    for item in text.split(","):
        rig, sep, rate = item.partition("@")
        if not sep or not (ROOT / "config" / f"{rig}.yaml").is_file():
            raise SystemExit(f"bench/realtime_layouts.py: --cases {item!r}: expected <rig>@<Hz> of a config/<rig>.yaml")
        cases.append((rig, float(rate)))
    return cases


def positive_rates(cases: list[tuple[str, float]]) -> list[tuple[str, float]]:
    for rig, rate in cases:
        if not rate > 0:
            raise SystemExit(f"bench/realtime_layouts.py: {rig} at {rate:g} Hz: a rate must be > 0")
    return cases


def conditions_of(args: argparse.Namespace) -> list[Condition]:
    cases = positive_rates(parse_cases(args.cases, args.rates))
    busy = [int(b) for b in args.busy.split(",")]
    if min(busy) < 0:
        raise SystemExit(f"bench/realtime_layouts.py: --busy {args.busy!r}: counts of processes, 0 or more")
    fifos = [0, args.rt_priority] if args.rt_priority else [0]
    return [Condition(rig, rate, n, fifo) for rig, rate in cases for fifo in fifos for n in busy]


def fifo_permitted(priority: int) -> bool:
    return subprocess.run(["chrt", "--fifo", str(priority), "true"], capture_output=True, check=False).returncode == 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=8.0, help="each run's duration (CPU: all but 1 s each end)")
    parser.add_argument("--rates", default="100,500,1000", help="Hz of single_pam, comma separated")
    parser.add_argument("--cases", default="", help="rig@Hz,... (e.g. cylinder_force@1000); replaces --rates")
    parser.add_argument("--busy", default="0,1,2", help="busy processes beside, comma separated")
    parser.add_argument("--rt-priority", type=int, default=0, help="also every pam-run at SCHED_FIFO N")
    parser.add_argument("--layouts", default=",".join(LAYOUTS), help=f"of {', '.join(LAYOUTS)}")
    parser.add_argument("--domain-id", type=int, default=200, help="loop's; nodes +1, pair +2")
    parser.add_argument(
        "--loop-arg",
        action="append",
        default=[],
        help="a pam-run option for the loop layout's runs only, e.g. --loop-arg=--stall-limit=1 (repeatable)",
    )
    parser.add_argument("--inprocess-child", nargs=2, metavar=("RIG", "HZ"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    EXTRA_LOOP_ARGS.extend(args.loop_arg)
    if args.inprocess_child:
        inprocess_child(args.inprocess_child[0], float(args.inprocess_child[1]), args.seconds)
        return
    layouts = [name for name in LAYOUTS if name in args.layouts.split(",")]
    unknown = set(args.layouts.split(",")) - set(LAYOUTS)
    if unknown or not layouts:
        parser.error(f"--layouts {args.layouts!r}: of {', '.join(LAYOUTS)}")
    if args.seconds < 2 * MARGIN_S + 1:
        parser.error(f"--seconds must be at least {2 * MARGIN_S + 1:g} (1 s margin each end, 1 s counted)")
    if not 0 <= args.domain_id <= 230:
        parser.error("--domain-id: 0-230 (the layouts take it, +1 and +2)")
    if args.rt_priority and not fifo_permitted(args.rt_priority):
        print(f"note: chrt --fifo {args.rt_priority} is not permitted here: no FIFO rows", flush=True)
        args.rt_priority = 0
    conditions = conditions_of(args)
    started, load_before = utc_now(), load()
    print(f"started {started}, load average {load_before}", file=sys.stderr, flush=True)
    results: dict[tuple[str, Condition], list[Figures]] = {}
    for round_ in range(args.runs):
        print(f"round {round_ + 1}/{args.runs}: load average {load()}", file=sys.stderr, flush=True)
        for cond in conditions:
            for layout in layouts:
                if cond.fifo and layout not in RUN_LAYOUTS:
                    continue
                figures = run_case(layout, cond, args.seconds, args.domain_id)
                results.setdefault((layout, cond), []).append(figures)
                print(run_line(layout, cond, figures), file=sys.stderr, flush=True)
    example = pam_run_command("loop", conditions[0], args.seconds, Path("OUT"), args.domain_id)
    example[:3] = ["pam-run"]
    print(f"\ncommand: {shlex.join(sys.orig_argv)}")
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores ({available_cores()} usable), Linux {platform.release()}, "
        f"Python {platform.python_version()}"
    )
    print(f"date: {started} to {utc_now()}; load average (1 / 5 / 15 min) before {load_before}, after {load()}")
    print(f"each pam-run: {shlex.join(example)} (--layout nodes: --domain-id +1)")
    print(f"busy processes: {shlex.join(BUSY)} x N, started before each run and killed after it\n")
    print(
        f"medians of {args.runs} runs of {args.seconds:g} s; CPU over the middle {args.seconds - 2 * MARGIN_S:g} s "
        "of each run, per tick; controller's share: applied pressures it drove from its first to the end\n"
    )
    table(results, conditions, layouts)


if __name__ == "__main__":
    main()
