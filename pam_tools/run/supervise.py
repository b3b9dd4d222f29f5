"""The processes of one `pam-run`: start them from the plan, watch them, stop them in order.

Every node runs in its own process group with PR_SET_PDEATHSIG (no node outlives pam-run, even
a SIGKILLed one); the run ends when the plant exits 0, or when any other process dies first
(with --keep-going a dead controller is reported and the run goes on: the regulator fails
safe). Teardown sends SIGINT in STOP_ORDER (the recorder last, so it records the others' last
messages), and kills what has not ended after the plan's stop timeout.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pam_tools.run.directory import RunError
from pam_tools.run.plan import NodeLaunch, RunPlan

STOP_ORDER = ("plant", "controller", "reference", "regulator", "live", "recorder")
POLL_INTERVAL_S = 0.1
# a dead regulator: the plant's own applied watch goes safe within 2 of its periods (40 ms at the slowest
# shipped rate, 50 Hz); the teardown waits for the plant to say so in its log (at most this long), so that
# safe state is the plant's and is recorded. Stopped at once, a death seen within 20 ms of a 100 Hz plant's
# watch would end the plant before it (no stale report in the bag: test_attacks[realtime]); a fixed 0.2 s
# wait is too short on a loaded machine (the plant's log can end without the report)
REGULATOR_DEATH_WAIT_MAX_S = 2.0
PLANT_SAFE = "no pressure/applied for"  # the plant's log line when its applied watch goes safe
PLANT_DRIVEN = "pressure/applied is back"  # ... and when the regulator drives again


class Ticker(typing.Protocol):
    """What the supervision loop calls between polls (the progress line)."""

    def poll(self) -> None: ...

    def close(self) -> None: ...


@dataclass
class Process:
    role: str
    name: str
    popen: subprocess.Popen[bytes]
    log: Path


@dataclass
class Outcome:
    """How the run's processes ended: the first that failed (None: the plant completed), the
    controllers lost under --keep-going, and every process (to check the recorder's exit code)."""

    failure: Process | None
    lost: list[Process] = field(default_factory=list)
    processes: list[Process] = field(default_factory=list)

    def of_role(self, role: str) -> Process:
        return next(p for p in self.processes if p.role == role)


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


def start(node: NodeLaunch, env: typing.Mapping[str, str], logs: Path) -> Process:
    """Start one node, its stdout and stderr into logs/<name>.log."""
    log = logs / f"{node.name}.log"
    try:
        handle = log.open("wb")
    except OSError as err:
        raise RunError(f"cannot write {log}: {err.strerror}") from None
    popen = subprocess.Popen(
        node.command(sys.executable),
        stdout=handle,
        stderr=subprocess.STDOUT,
        env=dict(env),
        stdin=subprocess.DEVNULL,
        preexec_fn=die_with_parent(os.getpid()),  # noqa: PLW1509 (async-signal-safe calls only)
    )
    handle.close()
    return Process(node.role, node.name, popen, log)


def stop(process: Process, timeout_s: float = 10.0) -> None:
    """SIGINT (the node closes cleanly), SIGKILL after `timeout_s`."""
    if process.popen.poll() is None:
        process.popen.send_signal(signal.SIGINT)
        try:
            process.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.popen.kill()
            process.popen.wait()


def stop_all(processes: list[Process], timeout_s: float) -> None:
    for role in STOP_ORDER:
        for process in processes:
            if process.role == role:
                stop(process, timeout_s)


def plant_reported_safe(log: Path) -> bool:
    """True if the plant's last word on its applied stream (its log) is that it went safe."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return False
    return text.rfind(PLANT_SAFE) > text.rfind(PLANT_DRIVEN)


def wait_for_plant_safe(plant: Process, max_s: float = REGULATOR_DEATH_WAIT_MAX_S) -> None:
    """After the regulator died: until the plant's own watch has gone safe (its log says so), the plant
    has exited, or `max_s` passed."""
    deadline = time.monotonic() + max_s
    while time.monotonic() < deadline and plant.popen.poll() is None and not plant_reported_safe(plant.log):
        time.sleep(0.02)


def supervise(
    processes: list[Process], progress: Ticker, keep_going: bool = False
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
                print(f"pam-run: controller {process.name} exited with code {code}; the run goes on", file=sys.stderr)
                lost.append(process)
                continue
            if process.role == "regulator":
                wait_for_plant_safe(plant)
            return process, lost
        progress.poll()
        time.sleep(POLL_INTERVAL_S)


def run_processes(plan: RunPlan, make_progress: Callable[[], Ticker]) -> Outcome:
    """Start the plan's nodes in order, supervise them, and always stop all of them in STOP_ORDER.

    `make_progress` is called after the forks (the progress line's own rclpy node is not
    inherited by the nodes).
    """
    processes: list[Process] = []
    progress: Ticker | None = None
    try:
        for node in plan.nodes:
            processes.append(start(node, plan.env, plan.logs_dir))
        progress = make_progress()
        failure, lost = supervise(processes, progress, plan.keep_going)
    finally:
        if progress is not None:
            progress.close()
        stop_all(processes, plan.stop_timeout_s)
    return Outcome(failure, lost, processes)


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
        print(
            f"pam-run: {process.name} exited with code {code}: {errors[-1][len('error:') :].strip()} "
            f"(log: {process.log})",
            file=sys.stderr,
        )
    else:
        print(f"pam-run: {process.name} exited with code {code}; last log lines:\n{tail(process.log)}", file=sys.stderr)
