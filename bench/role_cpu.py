"""CPU per control period of each process of a realtime run, measured inside the run (start-up excluded).

    .venv/bin/python bench/role_cpu.py [--base DIR] [--runs 3] [--seconds 8] [--cases single_pam@1000]
        [--rt-priority 50] [--domain-id 77]

Starts `pam-run --mode realtime` (one process per node) and, from the 2nd second to 1 s before its
end, reads user + sys CPU of each of its node processes from /proc: CPU per period =
CPU seconds in that window / periods in it (`control_rate_hz` x window; every thread's run time from
/proc/<pid>/task/*/schedstat, `pam_tools.run.rate_check.process_cpu_s`). So start-up, the rate
check and shutdown, which `bench/rig_side_ab.py`'s whole-command figure includes, are left out,
and the cost of one delivery shows in the process that pays it (plant: publish, regulator: take,
deserialise, callback). `--base DIR`: the same of another tree (e.g. `git archive` of the branch
before a change, run with PYTHONPATH=DIR), interleaved run by run with this one, medians printed
with the load average. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from pam_tools.run.rate_check import process_cpu_s  # noqa: E402

ROLES = {  # module in a node process's command line -> role
    "pam_sim.plant_node": "plant",
    "pam_control.regulator_node": "regulator",
    "pam_control.reference_node": "reference",
    "pam_control.controller_node": "controller",
    "pam_tools.bags.recorder_node": "recorder",
}


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (by the parent ids in /proc/<pid>/stat)."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        parents.setdefault(ppid, []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        found += children
        todo += children
    return found


def node_processes(root: int) -> dict[str, int]:
    """The run's node processes by role (descendants of pam-run whose command line names a node module)."""
    found = {}
    for pid in descendants(root):
        try:
            line = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        for module, role in ROLES.items():
            if module in line:
                found[role] = pid
    return found


def run_once(tree: Path, rig: str, rate: float, seconds: float, domain: int, rt_priority: int) -> dict[str, float]:
    """One realtime run of `tree`: us of CPU per period per role (and `all`) over the run's middle."""
    env = {**os.environ, "PYTHONPATH": str(tree), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory() as tmp:
        command = [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(tree / "config" / f"{rig}.yaml"),
            "--mode",
            "realtime",
        ]
        command += ["--duration", str(seconds), "--out", str(Path(tmp) / "run"), "--domain-id", str(domain)]
        command += ["--quiet", "--no-rate-check", "--set", f"rig.timing.control_rate_hz={rate}"]
        if rt_priority:
            command += ["--rt-priority", str(rt_priority)]
        run = subprocess.Popen(command, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while len(processes := node_processes(run.pid)) < len(ROLES):
            if run.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"pam-run ended or never started its nodes: {run.communicate()[1][-2000:]}")
            time.sleep(0.1)
        start_log = Path(tmp) / "run" / "logs" / "plant_sim.log"
        while "graph ready" not in (start_log.read_text() if start_log.exists() else ""):  # the plant ticks from here
            if run.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"pam-run ended or its plant never started: {run.communicate()[1][-2000:]}")
            time.sleep(0.05)
        time.sleep(1.0)
        window_s = seconds - 2.0
        before = {role: process_cpu_s(pid) for role, pid in processes.items()}
        time.sleep(window_s)
        after = {role: process_cpu_s(pid) for role, pid in processes.items()}
        try:
            _, stderr = run.communicate(timeout=60 + seconds)
        except subprocess.TimeoutExpired:  # a run that does not end (seen once) is stopped, not left
            stuck = descendants(run.pid)
            run.terminate()
            time.sleep(10.0)
            for pid in [*stuck, run.pid]:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            run.wait()
            raise SystemExit(f"pam-run of {tree} did not end within {60 + seconds:g} s: stopped") from None
        if run.returncode != 0:
            raise SystemExit(f"pam-run exited {run.returncode}: {stderr[-2000:]}")
    periods = rate * window_s
    figures = {role: 1e6 * (after[role] - before[role]) / periods for role in processes}
    figures["all"] = sum(figures.values())
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", type=Path, help="another tree, interleaved with this one")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--cases", default="single_pam@1000")
    parser.add_argument("--rt-priority", type=int, default=0)
    parser.add_argument("--domain-id", type=int, default=77)
    args = parser.parse_args()
    if args.seconds < 4.0:
        raise SystemExit("bench/role_cpu.py: --seconds must be at least 4 (1 s settle, 1 s margin)")
    trees = [("base", args.base.resolve())] if args.base else []
    trees.append(("this tree", ROOT))
    cases = [(c.split("@")[0], float(c.split("@")[1])) for c in args.cases.split(",")]
    results: dict[tuple[str, float, str], list[dict[str, float]]] = {}
    for round_ in range(args.runs):
        print(f"round {round_ + 1}/{args.runs}: load average {os.getloadavg()[0]:.2f}", flush=True)
        for rig, rate in cases:
            for label, tree in trees:
                figures = run_once(tree, rig, rate, args.seconds, args.domain_id, args.rt_priority)
                results.setdefault((rig, rate, label), []).append(figures)
                shown = ", ".join(f"{role} {us:.0f}" for role, us in sorted(figures.items()))
                print(f"  {rig} {rate:g} Hz {label}: us per period: {shown}", flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.2f}\n")
    roles = [*ROLES.values(), "all"]
    print(f"medians of {args.runs} runs, us of CPU per period over {args.seconds - 2.0:g} s of each run\n")
    print(f"| rig | rate (Hz) | tree | {' | '.join(roles)} |")
    print(f"|---|---|---|{'---|' * len(roles)}")
    for (rig, rate, label), runs in results.items():
        cells = " | ".join(f"{statistics.median(r[role] for r in runs):.0f}" for role in roles)
        print(f"| {rig} | {rate:g} | {label} | {cells} |")


if __name__ == "__main__":
    main()
