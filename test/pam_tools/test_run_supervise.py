"""pam-run's supervision without DDS: real processes (a small stand-in node script), run from a plan.

What is asserted: the run ends when the plant exits 0 and the others are stopped by SIGINT in
STOP_ORDER (recorder last); a dying controller ends the run as the failure, or with
--keep-going is reported as lost while the run goes on; a node's own `error:` line is what
pam-run reports; a node ignoring SIGINT is killed after the plan's stop timeout.
"""

from __future__ import annotations

import dataclasses
import os
import textwrap
from pathlib import Path
from typing import Any

import pytest

from pam_tools.run.cli import parse_args
from pam_tools.run.plan import NodeLaunch, RunPlan, plan_run
from pam_tools.run.supervise import Outcome, report_failure, run_processes

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "single_pam.yaml"

# A stand-in node: `<name> <behaviour> <dir> <names...>`. It writes <dir>/<name>.pid, then waits;
# on SIGINT it appends its name to <dir>/stopped and exits 0. Behaviours: `wait` (until SIGINT),
# `deaf` (ignores SIGINT), `exit:N` (exit N once every name has its .pid, with an `error:` line
# if N != 0), `after:NAME` (exit 0 once NAME's process has ended and pam-run's supervision loop
# has since polled twice, counted in <dir>/polls). Arguments after --ros-args are ignored.
NODE = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path

    args = sys.argv[1 : sys.argv.index("--ros-args")]
    name, behaviour, where, everyone = args[0], args[1], Path(args[2]), args[3:]

    def stopped(*_):
        with (where / "stopped").open("a") as log:
            log.write(name + "\\n")
        raise SystemExit(0)

    def wait_until(condition):
        deadline = time.monotonic() + 30.0
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.01)

    def polls():
        try:
            return int((where / "polls").read_text() or 0)
        except (OSError, ValueError):
            return 0

    def ended(other):
        try:
            pid = (where / f"{other}.pid").read_text()
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
        except (OSError, IndexError):
            return True

    signal.signal(signal.SIGINT, signal.SIG_IGN if behaviour == "deaf" else stopped)
    (where / f"{name}.pid.tmp").write_text(str(os.getpid()))
    (where / f"{name}.pid.tmp").rename(where / f"{name}.pid")
    kind, _, value = behaviour.partition(":")
    if kind in ("exit", "after"):
        wait_until(lambda: all((where / f"{n}.pid").exists() for n in everyone))
    if kind == "after":
        wait_until(lambda: ended(value))
        seen = polls()
        wait_until(lambda: polls() >= seen + 2)
        raise SystemExit(0)
    if kind == "exit":
        if int(value):
            print(f"error: {name} broke on purpose", flush=True)
        raise SystemExit(int(value))
    while True:
        time.sleep(0.02)
""")


@pytest.fixture(scope="module")
def base_plan(tmp_path_factory: pytest.TempPathFactory) -> RunPlan:
    out = tmp_path_factory.mktemp("supervise") / "run"
    return plan_run(parse_args([str(RIG), "--out", str(out), "--domain-id", "31", "--duration", "1"]))


def stand_in_plan(base: RunPlan, tmp_path: Path, behaviours: dict[str, str], **changes: Any) -> RunPlan:
    """The plan's nodes (same roles, names, order) replaced by stand-ins with the given behaviours."""
    (tmp_path / "node_stand_in.py").write_text(NODE)
    others = [n.name for n in base.nodes]
    nodes = tuple(
        NodeLaunch(
            n.role,
            n.name,
            "node_stand_in",
            ("--ignored",),
            (n.name, behaviours.get(n.name, "wait"), str(tmp_path), *others),
        )
        for n in base.nodes
    )
    env = {**base.env, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    plan = dataclasses.replace(base, nodes=nodes, env=env, out=tmp_path / "run", **changes)
    plan.logs_dir.mkdir(parents=True)
    return plan


class CountingTicker:
    """The progress line's place in the supervision loop: counts its polls into <dir>/polls."""

    def __init__(self, where: Path) -> None:
        self.path = where / "polls"
        self.polls = 0
        self.closed = False

    def poll(self) -> None:
        self.polls += 1
        self.path.with_suffix(".tmp").write_text(str(self.polls))
        self.path.with_suffix(".tmp").rename(self.path)  # never read half-written

    def close(self) -> None:
        self.closed = True


def supervised(plan: RunPlan, where: Path) -> tuple[Outcome, CountingTicker]:
    """run_processes with a CountingTicker, which must be made once (after the forks) and closed."""
    made: list[CountingTicker] = []

    def make() -> CountingTicker:
        made.append(CountingTicker(where))
        return made[-1]

    outcome = run_processes(plan, make)
    assert len(made) == 1 and made[0].closed
    return outcome, made[0]


def stopped(tmp_path: Path) -> list[str]:
    path = tmp_path / "stopped"
    return path.read_text().split() if path.exists() else []


def test_plant_completes_and_the_others_stop_in_order(base_plan: RunPlan, tmp_path: Path) -> None:
    plan = stand_in_plan(base_plan, tmp_path, {"plant_sim": "exit:0"})
    assert [n.name for n in plan.nodes] == ["recorder", "regulator", "reference", "pid", "plant_sim"]
    outcome, ticker = supervised(plan, tmp_path)
    assert outcome.failure is None and outcome.lost == []
    assert [p.popen.returncode for p in outcome.processes] == [0, 0, 0, 0, 0]
    assert stopped(tmp_path) == ["pid", "reference", "regulator", "recorder"]  # STOP_ORDER, recorder last
    assert outcome.of_role("recorder").log == plan.logs_dir / "recorder.log"
    assert ticker.polls >= 1


def test_a_dying_controller_ends_the_run(
    base_plan: RunPlan, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = stand_in_plan(base_plan, tmp_path, {"pid": "exit:3"})
    outcome, _ = supervised(plan, tmp_path)
    assert outcome.failure is not None and outcome.failure.name == "pid" and outcome.failure.popen.returncode == 3
    assert stopped(tmp_path) == ["plant_sim", "reference", "regulator", "recorder"]  # the plant first
    capsys.readouterr()
    report_failure(outcome.failure)
    assert capsys.readouterr().err == (
        f"pam-run: pid exited with code 3: pid broke on purpose (log: {plan.logs_dir / 'pid.log'})\n"
    )


def test_with_keep_going_a_dying_controller_is_lost_and_the_run_goes_on(
    base_plan: RunPlan, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = stand_in_plan(base_plan, tmp_path, {"pid": "exit:3", "plant_sim": "after:pid"}, keep_going=True)
    capsys.readouterr()
    outcome, _ = supervised(plan, tmp_path)
    assert outcome.failure is None  # the plant completed
    assert [p.name for p in outcome.lost] == ["pid"] and outcome.lost[0].popen.returncode == 3
    assert capsys.readouterr().err == "pam-run: controller pid exited with code 3; the run goes on\n"
    assert stopped(tmp_path) == ["reference", "regulator", "recorder"]


@pytest.mark.slow
def test_a_node_deaf_to_sigint_is_killed_after_the_stop_timeout(base_plan: RunPlan, tmp_path: Path) -> None:
    plan = stand_in_plan(base_plan, tmp_path, {"plant_sim": "exit:0", "reference": "deaf"}, stop_timeout_s=0.5)
    outcome, _ = supervised(plan, tmp_path)
    assert outcome.of_role("reference").popen.returncode == -9  # SIGKILL after 0.5 s
    assert stopped(tmp_path) == ["pid", "regulator", "recorder"]


def test_a_dead_regulators_teardown_waits_for_the_plants_own_safe_report(tmp_path: Path) -> None:
    """The plant's log says it went safe 0.3 s after the regulator's death: the wait ends then, not at a
    fixed 0.2 s (too short on a loaded machine: the plant was stopped before its report); a log whose last
    word is `back` (driven) is not safe; no report at all: the wait ends at its bound."""
    import subprocess
    import sys
    import threading
    import time

    from pam_tools.run.supervise import PLANT_DRIVEN, PLANT_SAFE, Process, plant_reported_safe, wait_for_plant_safe

    log = tmp_path / "plant_sim.log"
    log.write_text(f"[ERROR] {PLANT_SAFE} 2 periods: safe pressure\n[WARN] {PLANT_DRIVEN}: the regulator drives\n")
    assert not plant_reported_safe(log)
    popen = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        plant = Process("plant", "plant_sim", popen, log)

        def report() -> None:
            time.sleep(0.3)
            with log.open("a") as stream:
                stream.write(f"[ERROR] {PLANT_SAFE} 2 periods: safe pressure [0.0] Pa\n")

        threading.Thread(target=report).start()
        started = time.monotonic()
        wait_for_plant_safe(plant, max_s=5.0)
        waited = time.monotonic() - started
        assert 0.25 <= waited < 2.0 and plant_reported_safe(log)
        log.write_text(f"[WARN] {PLANT_DRIVEN}\n")
        started = time.monotonic()
        wait_for_plant_safe(plant, max_s=0.3)
        assert 0.3 <= time.monotonic() - started < 1.5
    finally:
        popen.kill()
        popen.wait()
