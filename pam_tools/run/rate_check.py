"""Can this machine hold the rig's control rate? The bare rclpy pair, measured, and what it predicts.

A realtime run on a machine too slow for its rate would miss deadlines without a word. Before a
realtime graph starts, `pam-run` measures the least a two-node rclpy loop costs here, at the
rig's rate, and scales it by the measured graph-to-pair ratio:

- the bare pair: two processes with nothing of pam-rigs in them; a pacer publishes a
  sensor_msgs/JointState on a timer at the rate, an echo node sends each one straight back, the
  pacer takes the echo (two deliveries a period, through rclpy and Fast DDS, executor
  `rclpy.experimental.EventsExecutor`, the cheaper of rclpy's two: bench/rclpy_floor.py);
- `measure_pair` runs it in two fresh processes (`python -m pam_tools.run.rate_check --role ...`)
  and returns `PairFigures` (CPU of both processes in the counted window, echoes, round trip);
- `predict` (pure) turns those figures, the graph-to-pair ratio and the cores into a
  `RateVerdict`: the cores the graph will need, whether they fit, and the warning line.

The measuring functions import rclpy lazily (only the role processes do); `predict` and the
figures are plain Python, unit-tested with numbers (test/pam_tools/test_rate_check.py).

Long because: the pair's two role processes (`--role`) and the prediction from their figures are
one measurement, and the roles start as `python -m` of this module.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

# Graph CPU per control period / bare pair CPU per period (EventsExecutor), both in steady state,
# in the same run: realtime single PAM (5 processes: plant_sim, regulator, reference, pid,
# recorder) and cylinder_force, each at 100 / 500 / 1000 Hz, one process per node, UDP; the
# median of the rows. Measured 2026-12-13, 17:32-18:05 UTC, on the 2-core AMD EPYC here, loaded
# by other work (load average 8-25), with
#   .venv/bin/python bench/realtime_ratios.py --seconds 6 --repeats 2
# (its second round's 1000 Hz rows again with --rates 1000 --repeats 1), and a third round
# (--repeats 1) with the pair's final code (echo CPU from /proc over the pacer's window):
# 18 rows, 3.9-6.7, median 4.75; the third round alone 4.9.
GRAPH_TO_PAIR_CPU_RATIO = 4.75

# What a run that misses its rate can try, most effective first (docs/howto/realtime_lab_pc.md); none of them
# enters the prediction, which is of the default graph (one process per node, no SCHED_FIFO).
LEVERS = (
    "--layout loop (the period by direct calls in one process, no DDS hop)",
    "--rt-priority N (SCHED_FIFO)",
    "--fused (plant and regulator in one process)",
    "a lower rig.timing.control_rate_hz",
)

# The share of the cores the graph may need and still hold its rate. The loop is a chain of
# processes (plant -> controller -> regulator -> plant) that must close within one period while
# the recorder and the reference compete with it. Measured: on a 2-core Intel machine the
# graph held 100 Hz with 0 misses at 0.81 of 2 cores (a 0.4 share), and missed 17.8 % at 500 Hz
# where it needed the whole machine. The limit sits between the held 0.4 and the saturated 1.0.
# (Here, at load average 8-25 from other work, every row of bench/realtime_ratios.py missed,
# down to 0.44 cores (single PAM, 100 Hz: 20.6 % missed): load is caught by the pair's own round
# trip, not by this share.)
CORE_SHARE_LIMIT = 0.5

# The pair itself must keep up: echoes taken of periods expected in the window (timer and echo).
PAIR_KEEP_UP_SHARE = 0.95

CHECK_SECONDS = 0.5  # counted window of pam-run's check (plus the two processes' start and discovery)
DISCOVERY_TIMEOUT_S = 5.0  # the pacer waits at most this long for the echo to match
TOPIC_ROOT = "/pam_rate_check"  # + /<token>/out and /<token>/back, one token per measurement


def pair_topics(token: str) -> tuple[str, str]:
    """The pair's two topics for one measurement. A token of its own per measurement (`measure_pair`)
    keeps two checks on one domain apart (two pam-run started together): with shared topics each
    echo sent back both pacers' pings and each pacer took the other's echoes (measured at 200 Hz:
    the pair's CPU +40-50 %, round trips matched to the wrong ping)."""
    if not token.isalnum():
        raise ValueError(f"rate check token {token!r}: letters and digits only")
    return f"{TOPIC_ROOT}/t{token}/out", f"{TOPIC_ROOT}/t{token}/back"


class RateCheckError(RuntimeError):
    """The pair could not be measured (a process failed, discovery timed out): one line why."""


@dataclass(frozen=True)
class PairFigures:
    """One measurement of the bare pair at `rate_hz` over the counted window."""

    rate_hz: float
    sent: int  # pings the pacer's timer published in the window
    echoed: int  # echoes it took back
    cpu_s: float  # user + sys of both processes over the window
    wall_s: float  # the window
    rtt_p50_ms: float
    rtt_p99_ms: float
    executor: str = "events"
    unmatched: int = 0  # echoes of no ping of this pacer (another check's, a stray's): 0 on topics of its own

    @property
    def cores(self) -> float:
        """CPU seconds of both processes per wall second."""
        return self.cpu_s / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def cpu_per_period_s(self) -> float:
        """CPU of both processes per ping sent (one control period's worth of the pair)."""
        return self.cpu_s / self.sent if self.sent else math.nan

    @property
    def expected(self) -> int:
        """Periods in the window at the rate."""
        return max(1, round(self.rate_hz * self.wall_s))

    @property
    def kept_up(self) -> bool:
        """Echoes taken for at least PAIR_KEEP_UP_SHARE of the window's periods."""
        return self.echoed >= PAIR_KEEP_UP_SHARE * self.expected

    @classmethod
    def from_json(cls, pacer: Mapping[str, Any], echo_cpu_s: float, rate_hz: float, executor: str) -> PairFigures:
        return cls(
            rate_hz=rate_hz,
            sent=int(pacer["sent"]),
            echoed=int(pacer["echoed"]),
            cpu_s=float(pacer["cpu_s"]) + echo_cpu_s,
            wall_s=float(pacer["wall_s"]),
            rtt_p50_ms=float(pacer["rtt_p50_ms"]),
            rtt_p99_ms=float(pacer["rtt_p99_ms"]),
            executor=executor,
            unmatched=int(pacer.get("unmatched", 0)),
        )


@dataclass(frozen=True)
class RateVerdict:
    """What the pair predicts for the graph at the rig's rate."""

    rate_hz: float
    pair: PairFigures
    ratio: float  # graph CPU per period / pair CPU per period
    cores: int  # cores this process may run on
    graph_cores: float  # predicted: pair CPU per period x ratio x rate (a lower bound if the pair fell behind)
    limit_share: float

    @property
    def pair_cores_needed(self) -> float:
        """The pair's CPU per period at the full rate (what it needs, even where it fell behind)."""
        return self.pair.cpu_per_period_s * self.rate_hz

    @property
    def period_ms(self) -> float:
        return 1e3 / self.rate_hz

    def reasons(self) -> list[str]:
        """Why the rate is not expected to hold (empty: it is). Three tests, each measured here:
        the bare pair kept up with its timer, it closed its loop within one period 99 % of the
        time (a pair slower than that, e.g. on a machine loaded by others, misses deadlines
        itself), and the graph's predicted cores fit CORE_SHARE_LIMIT of the cores."""
        found = []
        if not self.pair.kept_up:
            found.append(f"the bare pair fell behind: {self.pair.echoed} echoes of {self.pair.expected} periods")
        if not self.pair.rtt_p99_ms <= self.period_ms:
            rtt = self.pair.rtt_p99_ms
            found.append(f"the bare pair's round trip p99 {rtt:.2f} ms exceeds the period {self.period_ms:.3g} ms")
        if not self.graph_cores <= self.limit_share * self.cores:
            found.append(f"the graph's {self.graph_cores:.2f} cores exceed {self.limit_share:g} of {self.cores} cores")
        return found

    @property
    def holds(self) -> bool:
        """True: the graph is expected to hold the rate (no reason against it)."""
        return not self.reasons()

    def summary(self) -> str:
        """One line of numbers: the pair, the prediction, the load."""
        pair = self.pair
        at_least = "" if pair.kept_up else "at least "
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
        return (
            f"rate {self.rate_hz:g} Hz: bare rclpy pair needs {self.pair_cores_needed:.2f} cores, "
            f"round trip p50/p99 {pair.rtt_p50_ms:.2f}/{pair.rtt_p99_ms:.2f} ms; the graph ~{self.ratio:g} x that "
            f"= {at_least}{self.graph_cores:.2f} cores of {self.cores} (load average {load:.1f})"
        )

    def warning(self, levers: Sequence[str] = LEVERS) -> str:
        """The line pam-run prints when the rate is not expected to hold ('' when it is); `levers`:
        what the run could still try (pam-run leaves out the ones it already uses)."""
        reasons = self.reasons()
        if not reasons:
            return ""
        return f"warning: {self.summary()}: expect missed deadlines ({'; '.join(reasons)}); try {', '.join(levers)}"


def available_cores() -> int:
    """Cores this process may run on (its affinity mask; the machine's count elsewhere)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def predict(
    pair: PairFigures,
    cores: int,
    ratio: float = GRAPH_TO_PAIR_CPU_RATIO,
    limit_share: float = CORE_SHARE_LIMIT,
) -> RateVerdict:
    """The graph's cores at the pair's rate: pair CPU per period x ratio x rate, against the cores.

    A pair that fell behind sent fewer pings than periods, so its CPU per ping is what one period
    costs at least; the prediction is then a lower bound, and the verdict is "will not hold"
    whatever the cores (the bare pair alone could not keep the rate).
    """
    if not (cores >= 1 and ratio > 0 and 0 < limit_share <= 1):
        raise ValueError(f"cores {cores}, ratio {ratio}, limit share {limit_share}: out of range")
    graph_cores = pair.cpu_per_period_s * ratio * pair.rate_hz
    return RateVerdict(pair.rate_hz, pair, ratio, cores, graph_cores, limit_share)


# --- the measuring processes (rclpy, imported lazily) ------------------------------------------


def _executor(kind: str) -> Any:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    return EventsExecutor() if kind == "events" else SingleThreadedExecutor()


def _qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def run_echo(kind: str, timeout_s: float, token: str = "0") -> None:
    """Send every JointState on the token's out topic back on its back topic, until killed (or `timeout_s`).
    Its CPU is read from outside (`process_cpu_s`) over the pacer's window."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init(args=[])
    out_topic, back_topic = pair_topics(token)
    node = rclpy.create_node("rate_check_echo")
    back = node.create_publisher(JointState, back_topic, _qos())
    node.create_subscription(JointState, out_topic, back.publish, _qos())
    executor = _executor(kind)
    executor.add_node(node)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def run_pacer(kind: str, rate_hz: float, seconds: float, settle_s: float = 0.1, token: str = "0") -> dict[str, float]:
    """Publish at `rate_hz` for `seconds` once the echo is matched, take the echoes; this process's
    figures. Prints `start` and `end` lines at the window's edges (the parent reads the echo's CPU
    then), and returns at once after it: no waiting for echoes still queued on a slow machine."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init(args=[])
    out_topic, back_topic = pair_topics(token)
    node = rclpy.create_node("rate_check_pacer")
    out = node.create_publisher(JointState, out_topic, _qos())
    sent: dict[int, float] = {}
    round_trips: list[float] = []
    unmatched = [0]

    def on_echo(msg: JointState) -> None:
        start = sent.pop(msg.header.stamp.nanosec, None)
        if start is not None:
            round_trips.append(time.perf_counter() - start)
        else:
            unmatched[0] += 1

    back = node.create_subscription(JointState, back_topic, on_echo, _qos())
    msg = JointState(name=["a", "b"], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    count = [0]

    def tick() -> None:
        count[0] += 1
        msg.header.stamp.nanosec = count[0] % 1_000_000_000
        sent[msg.header.stamp.nanosec] = time.perf_counter()
        out.publish(msg)

    executor = _executor(kind)
    executor.add_node(node)
    give_up = time.monotonic() + DISCOVERY_TIMEOUT_S
    while out.get_subscription_count() == 0 or back.get_publisher_count() == 0:
        if time.monotonic() > give_up:
            raise RateCheckError(f"the echo process did not match within {DISCOVERY_TIMEOUT_S:g} s")
        executor.spin_once(timeout_sec=0.01)
    settle = time.monotonic() + settle_s  # both sides' matching done, not only this side's
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.01)
    print("start", flush=True)
    timer = node.create_timer(1.0 / rate_hz, tick)
    cpu0, wall0 = time.process_time(), time.monotonic()
    while time.monotonic() - wall0 < seconds:
        executor.spin_once(timeout_sec=0.01)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    print("end", flush=True)
    timer.cancel()
    round_trips.sort()
    return {
        "sent": count[0],
        "echoed": len(round_trips),
        "cpu_s": cpu,
        "wall_s": wall,
        "rtt_p50_ms": percentile_ms(round_trips, 0.5),
        "rtt_p99_ms": percentile_ms(round_trips, 0.99),
        "unmatched": unmatched[0],
    }


def percentile_ms(sorted_s: list[float], q: float) -> float:
    """The q-quantile of sorted seconds, in ms (nearest rank; NaN of nothing)."""
    if not sorted_s:
        return math.nan
    return sorted_s[min(len(sorted_s) - 1, int(q * len(sorted_s)))] * 1e3


def process_cpu_s(pid: int) -> float:
    """CPU time of every thread of process `pid` so far [s], from /proc/<pid>/task/*/schedstat (ns)."""
    total_ns = 0
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return math.nan
    for task in tasks:
        try:
            with open(f"/proc/{pid}/task/{task}/schedstat") as stat:
                total_ns += int(stat.read().split()[0])
        except (OSError, ValueError, IndexError):
            continue  # a thread that ended meanwhile
    return total_ns / 1e9


def measure_pair(
    rate_hz: float,
    seconds: float,
    env: Mapping[str, str],
    executor: str = "events",
    python: str = sys.executable,
) -> PairFigures:
    """The bare pair at `rate_hz` in two fresh processes of `env` (its ROS_DOMAIN_ID, discovery range
    and transport); CPU of both over the pacer's counted window (the echo's read from /proc at the
    window's edges). The echo is killed once the window is over. RateCheckError if it cannot run."""
    from pam_tools.run.supervise import die_with_parent  # here: the role processes need none of pam-run

    token = uuid.uuid4().hex[:12]  # topics of this measurement's own (pair_topics)
    me = [python, "-m", "pam_tools.run.rate_check", "--executor", executor, "--seconds", str(seconds), "--token", token]
    timeout = DISCOVERY_TIMEOUT_S + seconds + 15.0

    def spawn(*args: str, output: int) -> subprocess.Popen[str]:
        # as every node of pam-run: ended by the kernel when pam-run dies, even by SIGKILL (else they
        # would run on for up to `timeout`, 20 s, measuring and loading the machine the run then uses)
        return subprocess.Popen(
            [*me, *args],
            env=dict(env),
            stdout=output,
            stderr=output,
            stdin=subprocess.DEVNULL,
            text=True,
            preexec_fn=die_with_parent(os.getpid()),  # noqa: PLW1509 (no threads yet: before the watchdog)
        )

    echo = spawn("--role", "echo", "--timeout", str(timeout), output=subprocess.DEVNULL)  # killed, never read
    pacer = spawn("--role", "pacer", "--rate", str(rate_hz), output=subprocess.PIPE)

    def kill_both() -> None:
        pacer.kill()
        echo.kill()

    watchdog = threading.Timer(timeout, kill_both)
    watchdog.start()
    try:
        assert pacer.stdout is not None
        lines = iter(pacer.stdout.readline, "")
        marks = {}
        for line in lines:
            word = line.strip()
            if word in ("start", "end"):
                marks[word] = process_cpu_s(echo.pid)
                if word == "end":
                    break
        figures_line = next(lines, "")
    finally:
        watchdog.cancel()
        kill_both()  # measuring processes with nothing to close: their figures are in
        echo.wait()
        pacer.wait()
    if "end" not in marks or not figures_line.strip():
        assert pacer.stderr is not None
        last = (pacer.stderr.read().strip().splitlines() or [f"exit code {pacer.returncode}"])[-1]
        raise RateCheckError(f"the pair's pacer process failed: {last}")
    echo_cpu_s = marks["end"] - marks.get("start", math.nan)
    if not echo_cpu_s >= 0:
        raise RateCheckError("the pair's echo process ended before the window did")
    return PairFigures.from_json(json.loads(figures_line), echo_cpu_s, rate_hz, executor)


def main(argv: list[str] | None = None) -> None:
    """One process of the pair: `--role pacer|echo`; prints its figures as one JSON line."""
    parser = argparse.ArgumentParser(description="one process of the bare rclpy pair (pam_tools.run.rate_check)")
    parser.add_argument("--role", choices=("pacer", "echo"), required=True)
    parser.add_argument("--executor", choices=("single_threaded", "events"), default="events")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--seconds", type=float, default=CHECK_SECONDS)
    parser.add_argument("--token", default="0", help="the measurement's topics (pair_topics)")
    parser.add_argument(
        "--timeout", type=float, default=30.0, help="echo: end after this long (measure_pair kills it sooner)"
    )
    args = parser.parse_args(argv)
    try:
        if args.role == "echo":
            run_echo(args.executor, args.timeout, args.token)
            return
        figures = run_pacer(args.executor, args.rate, args.seconds, token=args.token)
    except RateCheckError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
