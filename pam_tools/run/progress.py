"""What `pam-run` shows while and after it runs: the progress line and the summary.

`Progress` reads /clock on a terminal (simulated seconds of the total, real-time factor);
`summarise` reads the bag back, writes metrics.json/.md and plot.png and prints the table. In
realtime it also gives the loop's timing (`LoopTiming`: missed deadlines as the plant counted them,
what the bag lost, sensor-to-command latency and watchdog trips from /diagnostics) and whether pam-run's
start-up rate check warned. In both modes: who drove the steady-state ticks and the start-up
delay (`pam_tools.run.control_share`), judged against the run's `Verdict` (its exit code).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pam_interfaces import topics
from pam_interfaces.rig import MISSED_FACTOR, RigConfig
from pam_tools.run import transport
from pam_tools.run.control_share import DEFAULT_MIN_CONTROLLED_PCT, ControlShare, read_control_share


class Progress:
    """Simulated time of the total and real-time factor, read from /clock, on a terminal."""

    def __init__(self, env: Mapping[str, str], total_s: float, enabled: bool) -> None:
        self.total_s = total_s
        self.enabled = enabled
        self.sim_s = 0.0
        self.started = time.monotonic()
        self._node = None
        if enabled:
            # the nodes' domain and transport (their discovery range may be SUBNET with a loopback profile)
            os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", *transport.VARIABLES) if k in env})
            import rclpy
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock

            rclpy.init(args=[])
            self._rclpy = rclpy
            self._node = rclpy.create_node("pam_run_progress")
            self._node.create_subscription(
                Clock, topics.CLOCK, self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
            )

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


@dataclass(frozen=True)
class LoopTiming:
    """How a realtime run kept its rate, from what is recorded the same way on hardware.

    Missed deadlines are the plant's own count (/diagnostics `late_ticks`: samples more than
    MISSED_FACTOR periods after the one before, on its wall clock; the same in plant_sim and
    plant_daq), else (a bag without it, or whose last plant report is older than its last state)
    the gaps between the recorded state stamps, which also count the states the recorder lost;
    `lost_states` says how many it lost (the plant's `tick` count against the bag's).
    Latency from the regulator's /diagnostics reports (its receive time of each setpoint minus
    the state stamp it answers, reported once a second as p50 / p99 / max); watchdog trips from
    the regulator's and plant's /diagnostics counters (periods without a fresh command, the rig
    then held safe).
    """

    period_s: float
    intervals: int  # state-to-state intervals: the plant's (its states - 1), else the bag's
    missed: int  # of them longer than MISSED_FACTOR periods: the plant's count, else the bag's
    achieved_hz: float
    latency_ms_p50: float  # median of the regulator's once-a-second p50s (NaN: no report)
    latency_ms_p99: float  # the worst report's p99
    latency_ms_max: float  # the worst single setpoint
    regulator_watchdog_trips: int  # its last report's `stale_events`
    plant_stale_events: int  # the plant's last report's `applied_stale_events`
    recorded_states: int = 0  # states in the bag
    published_states: int = 0  # states the plant published (its last report's `tick` + 1; else the bag's)
    stale_references: int = 0  # ticks a controller ran on a reference > MISSED_FACTOR periods old (its last report)
    implausible_reports: int = 0  # /diagnostics values left out: no count, or counts the bag rules out (a stray?)

    @property
    def missed_pct(self) -> float:
        return 100.0 * self.missed / self.intervals if self.intervals else 0.0

    @property
    def lost_states(self) -> int:
        """States the plant published that the bag does not hold."""
        return max(self.published_states - self.recorded_states, 0)

    def line(self) -> str:
        """The summary line: misses first, then latency and the watchdog, then what the bag lost."""
        late = " (commands later than a period)" if self.latency_ms_max > self.period_s * 1e3 else ""
        tail = ""
        if self.lost_states:
            tail += f"; the bag lost {self.lost_states} of {self.published_states} states (the recorder fell behind)"
        if self.stale_references:
            tail += f"; {self.stale_references} ticks ran on a stale reference (the reference node fell behind)"
        if self.implausible_reports:
            tail += f"; {self.implausible_reports} implausible /diagnostics values left out (a stray with our keys?)"
        return (
            f"  realtime {1 / self.period_s:g} Hz: achieved {self.achieved_hz:.0f} Hz, missed deadlines "
            f"{self.missed} of {self.intervals} ({self.missed_pct:.2f} %); sensor-to-command latency "
            f"p50 {self.latency_ms_p50:.2f} / p99 {self.latency_ms_p99:.2f} / worst {self.latency_ms_max:.2f} ms"
            f"{late}; watchdog trips: regulator {self.regulator_watchdog_trips}, plant {self.plant_stale_events}{tail}"
        )


# /diagnostics is any node's topic (no provenance): a stray can publish a status with the plant's keys.
# Its values are read as counters only when they are integers in this range, and the plant's counts only
# within what the bag's own stamps allow (`loop_timing`); values outside those bounds are counted, not
# believed (else a stray's `tick=1 late_ticks=0` makes the summary say 0 of 1 missed, its 1e9 says
# 20000000 %, its '1.5' ends pam-run with a traceback).
COUNT_MAX = 10**12
# A realtime plant ticks on its timer's grid (missed periods are skipped, not caught up), so it cannot have
# published more states than periods fit between the first and last recorded stamp; the slack takes the
# first tick (before the timer starts) and the stamps' jitter.
TICK_SLACK_FACTOR, TICK_SLACK = 1.01, 3


def _count(value: object) -> int | None:
    """A /diagnostics counter: a non-negative integer string, else None (not a count)."""
    try:
        count = int(str(value))
    except ValueError:  # not an integer, or more digits than Python converts
        return None
    return count if 0 <= count <= COUNT_MAX else None


def _number(value: object) -> float | None:
    """A /diagnostics figure (a latency, ms): a finite non-negative float, else None."""
    try:
        number = float(str(value))
    except ValueError:
        return None
    return number if math.isfinite(number) and number >= 0 else None


def loop_timing(state_stamps_ns: Sequence[int], period_s: float, reports: Sequence[Mapping[str, str]]) -> LoopTiming:
    """The timing of a realtime run from its state stamps and its /diagnostics values (pure).

    `reports`: the key -> value maps of every DiagnosticStatus in recording order, each with its status name
    under "name". Missed deadlines: the plant's count where its reports cover the bag (their largest tick
    reaches its last state; an earlier report, e.g. of a run stopped before "run complete", or a restarted
    plant's, does not), bounded by the bag (each lost state hides at most two gaps), else the gaps between
    recorded states. Values that are no count, and plant counts the bag rules out, are left out and counted
    in `implausible_reports`."""
    stamps = np.asarray(state_stamps_ns, dtype=np.int64)
    dt_s = np.diff(stamps) / 1e9
    span_s = (stamps[-1] - stamps[0]) / 1e9 if len(stamps) > 1 else 0.0
    regulator = [r for r in reports if r.get("name") == "regulator"]
    plant = [r for r in reports if "applied_stale_events" in r]
    implausible = 0

    def figures(rows: Sequence[Mapping[str, str]], key: str, read: Any) -> list[Any]:
        nonlocal implausible
        values = [read(r[key]) for r in rows if key in r]
        implausible += sum(v is None for v in values)
        return [v for v in values if v is not None]

    def last_count(rows: Sequence[Mapping[str, str]], key: str) -> int:
        values = figures(rows, key, _count)
        return values[-1] if values else 0

    latency = [r for r in regulator if "latency_ms_p50" in r]
    p50s = figures(latency, "latency_ms_p50", _number)
    p99s, maxima = figures(latency, "latency_ms_p99", _number), figures(latency, "latency_ms_max", _number)

    bag_gaps = int(np.sum(dt_s > MISSED_FACTOR * period_s))
    max_published = int(span_s / period_s * TICK_SLACK_FACTOR) + TICK_SLACK if period_s > 0 else COUNT_MAX
    counts = []  # (tick, late_ticks) of each plant report that holds both
    for r in plant:
        if "tick" in r and "late_ticks" in r:
            tick, late = _count(r["tick"]), _count(r["late_ticks"])
            if tick is None or late is None or late > tick or tick + 1 > max(max_published, len(stamps)):
                implausible += 1
            else:
                counts.append((tick, late))
    last_tick = max((tick for tick, _ in counts), default=-1)
    if last_tick + 1 < len(stamps):  # no count, or none that covers the bag: the bag's gaps
        missed, published = bag_gaps, len(stamps)
    else:
        published = last_tick + 1  # ticks count from 0, one state each
        bound = bag_gaps + 2 * (published - len(stamps))  # a late tick the bag holds both states of is a gap
        claimed = max(late for _, late in counts)
        implausible += sum(late > bound for _, late in counts)
        missed = min(claimed, bound)
    intervals = max(published - 1, 0)
    stale_references = {r["name"]: n for r in reports if (n := _count(r.get("stale_references"))) is not None}
    implausible += sum(n > published for n in stale_references.values())  # more ticks than states: a stray's
    stale_references = {name: n for name, n in stale_references.items() if n <= published}
    return LoopTiming(
        period_s=period_s,
        intervals=intervals,
        missed=missed,
        # the plant's intervals over the recorded span (the first and last states are kept: the recorder loses
        # states it fell behind on mid-run, and the plant waits for the last ones' acks)
        achieved_hz=float(intervals / span_s) if span_s > 0 else math.nan,
        latency_ms_p50=float(np.median(p50s)) if p50s else math.nan,
        latency_ms_p99=max(p99s, default=math.nan),
        latency_ms_max=max(maxima, default=math.nan),
        regulator_watchdog_trips=last_count(regulator, "stale_events"),
        plant_stale_events=last_count(plant, "applied_stale_events"),
        recorded_states=len(stamps),
        published_states=published,
        stale_references=max(stale_references.values(), default=0),
        implausible_reports=implausible,
    )


def read_loop_timing(bag_dir: Path, namespace: str, period_s: float) -> LoopTiming:
    """`loop_timing` of a recorded run: its state stamps and /diagnostics, read from the bag."""
    from pam_interfaces import messages
    from pam_tools.bags.bag import read_topics

    state_topic = topics.resolve(namespace, topics.STATE)
    data = read_topics(bag_dir, [state_topic, topics.DIAGNOSTICS])
    states = data[state_topic].messages if state_topic in data else []
    arrays = data[topics.DIAGNOSTICS].messages if topics.DIAGNOSTICS in data else []
    reports = [
        {"name": status.name, **{kv.key: kv.value for kv in status.values}} for a in arrays for status in a.status
    ]
    return loop_timing([messages.stamp_ns(m.header.stamp) for m in states], period_s, reports)


def summarise(
    bag_dir: Path,
    out: Path,
    rig: RigConfig,
    controller: str,
    scenario: str,
    wall_s: float,
    quiet: bool,
    mode: str = "lockstep",
    rate_warning: str | None = None,
    verdict: Verdict | None = None,
) -> int:
    """Metrics of the recorded run into `out` and, unless quiet, the summary; its exit code.

    `mode` realtime adds the loop's timing (metrics.json `timing`) and the start-up rate check's
    outcome (`rate_warning`: the warning it printed, '' if it predicted the rate holds, None if it
    did not run). Who drove the steady-state ticks (`control_share`; metrics.json `control`) against
    `verdict`: 1 with one line on stderr when the run's controllers drove less than its minimum, else 0."""
    from pam_tools.bags.bag import iter_counts
    from pam_tools.bags.runs import load_run, run_metrics, write_report

    verdict = verdict or Verdict((controller,))
    run = load_run(bag_dir, rig.namespace)
    metrics: dict[str, Any] = run_metrics(run)
    share = read_control_share(
        bag_dir, rig.namespace, verdict.controllers, verdict.fallback, realtime=mode == "realtime"
    )
    failure = share.verdict(verdict.controllers, verdict.min_controlled_pct)
    metrics["control"] = control_metrics(share, verdict, mode, failure)
    counts = dict(iter_counts(bag_dir))
    metrics["run"] = {
        "rig": rig.name,
        "controller": controller,
        "scenario": scenario,
        "wall_time_s": wall_s,
        "sim_time_s": float(run.t_s[-1]),
        "real_time_factor": float(run.t_s[-1]) / wall_s,
        "message_counts": counts,
        # pressure messages of the wrong length in the bag (a stray's; the regulator refused them),
        # left out of the aligned series
        "pressure_messages_wrong_length": run.wrong_length,
        # what a second publisher sent on the plant's, the regulator's or the reference's topics
        # (the recorder keeps it under <namespace>/foreign/; not in the series above)
        "foreign_messages": {t: c for t, c in counts.items() if t.startswith(topics.foreign_topic(rig.namespace, ""))},
    }
    timing = read_loop_timing(bag_dir, rig.namespace, rig.timing.period_s) if mode == "realtime" else None
    if timing is not None:
        metrics["timing"] = {
            k: None if isinstance(v, float) and math.isnan(v) else v  # no latency report: null, not NaN
            for k, v in {**asdict(timing), "missed_pct": timing.missed_pct, "lost_states": timing.lost_states}.items()
        }
        metrics["run"]["rate_check"] = _rate_check_outcome(rate_warning)
    files = write_report(run, metrics, out, f"{rig.name} / {controller} / {scenario}")
    if not quiet:
        _print_summary(run, metrics, share, timing)
        print(f"  bag: {bag_dir}   report: {', '.join(str(f) for f in files)}")
    if failure is not None:
        print(f"pam-run: {failure}", file=sys.stderr)
        return 1
    return 0


def _rate_check_outcome(rate_warning: str | None) -> str:
    """metrics.json `run.rate_check`: not run (None), the warning it printed, or that the rate holds ('')."""
    if rate_warning is None:
        return "not run"
    return "warned: " + rate_warning if rate_warning else "rate expected to hold"


def _print_summary(run: Any, metrics: Mapping[str, Any], share: ControlShare, timing: LoopTiming | None) -> None:
    """The summary lines of a run: ticks and speed, tracking, steps, who drove it, timing, what was kept apart."""
    about = metrics["run"]
    title = f"{about['rig']} / {about['controller']} / {about['scenario']}"
    track = metrics["tracking"]
    steps = metrics["steps"]
    print(
        f"\n{title}: {len(run.t_s)} ticks, {sum(about['message_counts'].values())} messages recorded, "
        f"{about['wall_time_s']:.1f} s wall ({about['real_time_factor']:.2f}x real time)"
    )
    print(f"  RMSE {track['rmse']:.4g}   max error {track['max_abs_error']:.4g}   ({run.output_name}, SI units)")
    if steps:
        print(
            "  settling 2 % (s): "
            + ", ".join("not settled" if (t := s["settling_time_2pct_s"]) is None else f"{t:.2f}" for s in steps)
            + "   overshoot (%): "
            + ", ".join(f"{s['overshoot_pct']:.1f}" for s in steps)
        )
    print(control_line(share, metrics["control"]))
    if timing is not None:
        print(timing.line())
        print(f"  start-up rate check: {about['rate_check']}")
    foreign = about["foreign_messages"]
    if foreign:
        print(
            f"  {sum(foreign.values())} messages from a second publisher on the run's topics, kept apart "
            f"(not in the report): " + ", ".join(f"{t} {c}" for t, c in sorted(foreign.items()))
        )
    if run.wrong_length:
        print(
            f"  {run.wrong_length} pressure messages of the wrong length in the bag "
            "(refused by the regulator; left out of the report)"
        )


@dataclass(frozen=True)
class Verdict:
    """What a run must show to pass: its own controllers drove `min_controlled_pct` % of its steady-state
    ticks (`pam_tools.run.control_share`); `launched_ns`: the wall time (ns) its nodes were started, for the
    realtime start-up figure from there."""

    controllers: tuple[str, ...]
    fallback: str = ""
    min_controlled_pct: float = DEFAULT_MIN_CONTROLLED_PCT
    launched_ns: int | None = None


def control_metrics(share: ControlShare, verdict: Verdict, mode: str, failure: str | None) -> dict[str, Any]:
    """metrics.json `control`: the share, the ticks by driver, the start-up delay and on which clock."""

    def from_launch(log_ns: int | None) -> float | None:
        launched = verdict.launched_ns
        return None if mode != "realtime" or launched is None or log_ns is None else (log_ns - launched) / 1e9

    return {
        "controllers": list(verdict.controllers),
        "fallback": verdict.fallback,
        "steady_state_ticks": share.ticks,
        "controlled_pct": share.controlled_pct,
        "ticks_by_driver": dict(share.counts),
        "ticks_by_source": dict(share.by_source),
        "min_controlled_pct": verdict.min_controlled_pct,
        "passed": failure is None,
        # first state to the first controlled applied pressure, on the bag's log times
        "startup_delay_s": share.startup_delay_s,
        "startup_clock": "wall" if mode == "realtime" else "sim",
        # realtime: pam-run starting the nodes to the recorder receiving that pressure, and the first state (wall)
        "startup_from_launch_wall_s": from_launch(share.first_controlled_log_ns),
        "first_state_from_launch_wall_s": from_launch(share.first_state_log_ns),
    }


def control_line(share: ControlShare, control: Mapping[str, Any]) -> str:
    """The summary line of who drove: the share, the other drivers, the start-up delay and its clock."""
    delay = share.startup_delay_s
    startup = (
        "never drove"
        if delay is None
        else f"first controlled pressure {delay:.3f} s ({control['startup_clock']} time) after the first state"
    )
    if control["startup_from_launch_wall_s"] is not None:
        startup += f", {control['startup_from_launch_wall_s']:.2f} s after the nodes were started"
    verdict = "" if control["passed"] else f"  BELOW {control['min_controlled_pct']:g} %"
    return (
        f"  controlled {share.controlled_pct:.2f} % of {share.ticks} steady-state ticks "
        f"({', '.join(control['controllers'])}; {share.others()}){verdict}; {startup}"
    )
