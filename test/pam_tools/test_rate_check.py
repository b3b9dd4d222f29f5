"""pam-run's start-up rate check and the realtime summary.

Pure: the prediction (pair CPU per period x ratio x rate against the cores, a pair that fell
behind never "holds") and the loop timing of a realtime run (missed deadlines from state stamps,
latency and watchdog trips from /diagnostics values), with numbers. The plan: realtime runs the
check, lockstep and --no-rate-check do not, --require-rate with --no-rate-check is refused.
Real processes: the bare pair measured at 100 Hz keeps up; pam-run at 10 kHz (surely not held on
a 2-core machine: the bare pair alone falls behind) warns with numbers, still exits 0 and its
summary gives the misses; with --require-rate it exits 2 before any node starts or any
directory is made.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pam_interfaces.config import ConfigError
from pam_interfaces.messages import stamp_ns
from pam_tools.bags import analyze
from pam_tools.bags.bag import read_topics
from pam_tools.run import cli as run_module
from pam_tools.run.cli import check_rate, parse_args
from pam_tools.run.plan import plan_run, ros_environment
from pam_tools.run.progress import MISSED_FACTOR, loop_timing, read_loop_timing
from pam_tools.run.rate_check import PairFigures, measure_pair, predict

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "single_pam.yaml"
TEN_KHZ = ("--set", "rig.timing.control_rate_hz=10000", "--set", "rig.timing.integration_step_s=0.0001")


def pair(rate_hz: float, cpu_s: float, sent: int, echoed: int | None = None, wall_s: float = 0.5) -> PairFigures:
    return PairFigures(rate_hz, sent, sent if echoed is None else echoed, cpu_s, wall_s, 0.5, 0.9)


def test_a_pair_near_a_core_at_1khz_predicts_the_graph_cannot_hold_it() -> None:
    figures = pair(1000.0, cpu_s=0.37, sent=500)  # 0.74 ms of CPU per period: the Intel box
    assert figures.cpu_per_period_s == pytest.approx(0.74e-3) and figures.kept_up
    verdict = predict(figures, cores=2, ratio=5.0, limit_share=0.6)
    assert verdict.pair_cores_needed == pytest.approx(0.74)
    assert verdict.graph_cores == pytest.approx(3.7)
    assert not verdict.holds
    warning = verdict.warning()
    assert verdict.reasons() == ["the graph's 3.70 cores exceed 0.6 of 2 cores"]  # round trip p99 0.9 ms: in time
    for words in ("rate 1000 Hz", "needs 0.74 cores", "~5 x that = 3.70 cores of 2", "expect missed deadlines"):
        assert words in warning
    assert "--rt-priority" in warning and "--fused" in warning


def test_a_light_pair_holds_and_the_limit_is_a_share_of_the_cores() -> None:
    light = pair(100.0, cpu_s=0.0075, sent=50)  # 0.15 ms per period: 0.015 cores
    verdict = predict(light, cores=2, ratio=7.0, limit_share=0.6)
    assert verdict.graph_cores == pytest.approx(0.105) and verdict.holds and verdict.warning() == ""
    # 0.6 cores predicted: holds on 2 cores at a 0.6 share (limit 1.2), not on 1 core (limit 0.6 < 0.6 + eps)
    edge = pair(100.0, cpu_s=0.05, sent=50)  # 1 ms per period x 6 x 100 Hz = 0.6 cores
    assert predict(edge, cores=2, ratio=6.0, limit_share=0.6).holds
    assert not predict(edge, cores=1, ratio=6.01, limit_share=0.6).holds


def test_a_pair_that_fell_behind_never_holds_and_says_so() -> None:
    behind = pair(10000.0, cpu_s=0.6, sent=1200, echoed=300)  # 5000 periods expected in 0.5 s
    assert behind.expected == 5000 and not behind.kept_up
    verdict = predict(behind, cores=64, ratio=1.0, limit_share=1.0)  # cores would not matter
    assert not verdict.holds
    assert "the bare pair fell behind: 300 echoes of 5000 periods" in verdict.warning()
    assert "at least 5.00 cores of 64" in verdict.warning()


def test_a_pair_slower_than_one_period_never_holds() -> None:
    figures = PairFigures(100.0, 50, 50, cpu_s=0.005, wall_s=0.5, rtt_p50_ms=1.0, rtt_p99_ms=27.0)  # loaded machine
    verdict = predict(figures, cores=2, ratio=7.0, limit_share=0.6)
    assert verdict.graph_cores == pytest.approx(0.07)  # the CPU would fit
    assert verdict.reasons() == ["the bare pair's round trip p99 27.00 ms exceeds the period 10 ms"]
    assert "expect missed deadlines (the bare pair's round trip p99 27.00 ms" in verdict.warning()
    on_time = dataclasses.replace(figures, rtt_p99_ms=9.9)
    assert predict(on_time, cores=2, ratio=7.0, limit_share=0.6).holds


def test_predict_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="cores 0"):
        predict(pair(100.0, 0.01, 50), cores=0)
    with pytest.raises(ValueError, match="ratio -1"):
        predict(pair(100.0, 0.01, 50), cores=2, ratio=-1.0)


def test_loop_timing_counts_late_states_and_reads_the_diagnostics() -> None:
    period_ns = 1_000_000  # 1 kHz
    stamps = [k * period_ns for k in range(10)]
    stamps += [stamps[-1] + 2 * period_ns, stamps[-1] + 3 * period_ns]  # one interval of 2 periods: missed
    stamps += [stamps[-1] + int(1.4 * period_ns)]  # 1.4 periods: late, not missed (< MISSED_FACTOR)
    reports = [
        {
            "name": "regulator",
            "stale_events": "0",
            "latency_ms_p50": "0.4",
            "latency_ms_p99": "0.9",
            "latency_ms_max": "1.2",
        },
        {"name": "plant_sim", "applied_stale_events": "1"},
        {"name": "pid", "compute_ms": "0.1"},
        {
            "name": "regulator",
            "stale_events": "2",
            "latency_ms_p50": "0.6",
            "latency_ms_p99": "3.5",
            "latency_ms_max": "4.0",
        },
        {
            "name": "regulator",
            "stale_events": "3",
            "latency_ms_p50": "0.5",
            "latency_ms_p99": "0.8",
            "latency_ms_max": "0.9",
        },
        {"name": "plant_sim", "applied_stale_events": "4"},
    ]
    timing = loop_timing(stamps, 1e-3, reports)
    assert MISSED_FACTOR == 1.5
    assert (timing.intervals, timing.missed) == (12, 1)
    assert timing.missed_pct == pytest.approx(100 / 12)
    assert timing.achieved_hz == pytest.approx(1e9 / ((stamps[-1] - stamps[0]) / 12))
    assert (timing.latency_ms_p50, timing.latency_ms_p99, timing.latency_ms_max) == (0.5, 3.5, 4.0)
    assert (timing.regulator_watchdog_trips, timing.plant_stale_events) == (3, 4)
    line = timing.line()
    assert "missed deadlines 1 of 12 (8.33 %)" in line and "worst 4.00 ms (commands later than a period)" in line
    assert "bag lost" not in line and timing.lost_states == 0  # a bag from before the plant's count: its own
    empty = loop_timing([0], 1e-2, [])
    assert (empty.intervals, empty.missed, empty.missed_pct) == (0, 0, 0.0) and math.isnan(empty.latency_ms_p99)


def test_missed_deadlines_are_the_plants_count_and_the_states_the_bag_lost_are_said() -> None:
    """A recorder that fell behind loses states: the gaps it leaves in the bag are not missed deadlines
    (measured under load: bags of 3270-5650 of 6001 states, while the plant kept its rate)."""
    period_ns = 1_000_000
    kept = [k * period_ns for k in range(1000) if not 300 <= k < 700]  # 400 states lost in one stretch
    plant = {"name": "plant_sim", "applied_stale_events": "0", "tick": "999", "late_ticks": "3"}
    timing = loop_timing(kept, 1e-3, [{**plant, "tick": "500", "late_ticks": "1"}, plant])
    assert (timing.intervals, timing.missed, timing.recorded_states, timing.lost_states) == (999, 3, 600, 400)
    assert timing.missed_pct == pytest.approx(100 * 3 / 999)
    assert "missed deadlines 3 of 999 (0.30 %)" in timing.line()
    assert timing.line().endswith("; the bag lost 400 of 1000 states (the recorder fell behind)")
    # the plant's rate, not the bag's (it said 600 Hz: 599 recorded intervals over the 0.999 s span)
    assert timing.achieved_hz == pytest.approx(1000.0)


def test_a_plant_count_that_does_not_cover_the_bag_is_not_used() -> None:
    """The plant reports on events and at "run complete" only: a run stopped before the end keeps an earlier
    report, and a plant restarted mid-run reports its own ticks. Fewer states than the bag holds: the bag's gaps
    (these said "missed deadlines 0 of 1000" of a 6001-state bag, and 0 of 3000 across a 2 s gap)."""
    period_ns = 1_000_000
    plant = {"name": "plant_sim", "applied_stale_events": "1", "late_ticks": "0"}
    stopped = loop_timing([k * period_ns for k in range(6001)], 1e-3, [{**plant, "tick": "1000"}])
    assert (stopped.intervals, stopped.missed, stopped.published_states, stopped.lost_states) == (6000, 0, 6001, 0)
    second = [(5000 + k) * period_ns for k in range(3001)]  # the restarted plant's, 2 s after the first's last
    restarted = loop_timing([k * period_ns for k in range(3001)] + second, 1e-3, [{**plant, "tick": "3000"}] * 2)
    assert (restarted.intervals, restarted.missed, restarted.lost_states) == (6001, 1, 0)


def test_stale_references_are_said_and_garbage_counters_are_ignored() -> None:
    """Any node may publish on /diagnostics: a value that is not a count (or a latency that is not a
    number) is passed over, never a crash of the summary."""
    stamps = [k * 1_000_000 for k in range(100)]
    stamps[50:] = [t + 1_000_000 for t in stamps[50:]]  # one gap of 2 periods: the plant's one late tick
    reports = [
        {"name": "pid", "stale_references": "7"},
        {"name": "pid_fallback", "stale_references": "2"},
        {"name": "pid", "stale_references": "12"},
        {"name": "plant_sim", "applied_stale_events": "0", "tick": "99", "late_ticks": "1"},
        {"name": "plant_sim", "applied_stale_events": "x", "tick": "-5", "late_ticks": "nan"},  # a stray's
        {
            "name": "regulator",
            "stale_events": "1e9",
            "latency_ms_p50": "0.4",
            "latency_ms_p99": "inf",
            "latency_ms_max": "1",
        },
        {
            "name": "regulator",
            "stale_events": "2",
            "latency_ms_p50": "0.5",
            "latency_ms_p99": "0.9",
            "latency_ms_max": "1.1",
        },
    ]
    timing = loop_timing(stamps, 1e-3, reports)
    assert (timing.stale_references, timing.missed, timing.published_states) == (12, 1, 100)
    # a stray's claim of more stale ticks than the plant had states is left out, not believed
    liar = loop_timing(stamps, 1e-3, [*reports, {"name": "rogue", "stale_references": "5000"}])
    assert (liar.stale_references, liar.implausible_reports) == (12, 5)
    assert (timing.plant_stale_events, timing.regulator_watchdog_trips, timing.latency_ms_p99) == (0, 2, 0.9)
    assert timing.implausible_reports == 4  # applied_stale_events x, the row of tick -5, stale_events 1e9, p99 inf
    assert "; 12 ticks ran on a stale reference (the reference node fell behind); 4 implausible" in timing.line()


@pytest.mark.slow
def test_the_plan_runs_the_check_in_realtime_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def plan(*options: str):
        return plan_run(parse_args([str(RIG), "--out", str(tmp_path / "run"), "--domain-id", "31", *options]))

    realtime = plan("--mode", "realtime", "--layout", "nodes", "--require-rate")
    assert (realtime.rate_check, realtime.require_rate) == (True, True)
    loop = plan("--mode", "realtime")  # no DDS hop in the loop's period: nothing for the pair to predict
    assert (loop.layout, loop.rate_check) == ("loop", False)
    with pytest.raises(ConfigError, match=r"--require-rate.*--layout nodes"):
        plan("--mode", "realtime", "--require-rate")
    skipped = plan("--mode", "realtime", "--no-rate-check")
    assert (skipped.rate_check, skipped.require_rate) == (False, False)
    lockstep = plan()  # the rig's own mode: lockstep; nothing to check
    assert (lockstep.rate_check, lockstep.require_rate) == (False, False)
    with pytest.raises(ConfigError, match=r"--require-rate.*realtime only \(mode lockstep"):
        plan("--require-rate")  # a promise of a check that would never run: refused, not ignored
    with pytest.raises(ConfigError, match=r"--require-rate.*--no-rate-check"):
        plan("--mode", "realtime", "--require-rate", "--no-rate-check")

    def no_pair(*_: object, **__: object) -> PairFigures:
        raise AssertionError("lockstep measured the pair")

    monkeypatch.setattr(run_module, "measure_pair", no_pair)
    assert check_rate(lockstep) is None  # lockstep: no measurement, no warning


@pytest.mark.graph
def test_the_bare_pair_at_100_hz_keeps_up(ros_domain: int) -> None:
    env = ros_environment(ros_domain)  # as pam-run's nodes (its default transport), as pam-run's check measures
    figures = measure_pair(100.0, 0.5, env)
    assert 45 <= figures.sent <= 52 and figures.kept_up
    assert 0 < figures.cpu_per_period_s < 5e-3  # under half a period of CPU for two deliveries
    assert 0 < figures.rtt_p50_ms <= figures.rtt_p99_ms


def pam_run(*options: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run(
        [sys.executable, "-m", "pam_tools.run.cli", str(RIG), "--mode", "realtime", "--layout", "nodes", *options],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
        check=False,
    )


@pytest.mark.graph
def test_pam_run_at_10khz_warns_with_numbers_runs_and_prints_the_misses(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    # the machine misses at 10 kHz and the watchdog fills in: the warning and the misses are the point
    accept = ("--min-controlled", "0")
    result = pam_run(*TEN_KHZ, "--duration", "0.02", "--out", str(out), "--domain-id", str(ros_domain), *accept)
    assert result.returncode == 0, result.stderr[-2000:]
    warning = next(line for line in result.stderr.splitlines() if line.startswith("pam-run: warning: rate 10000 Hz"))
    assert "bare rclpy pair needs" in warning and "cores of" in warning and "expect missed deadlines" in warning
    assert result.stderr.index("pam-run: warning") < result.stderr.index("ROS_DOMAIN_ID=")  # before the graph
    summary = next(line for line in result.stdout.splitlines() if "missed deadlines" in line)
    assert "realtime 10000 Hz" in summary and "sensor-to-command latency" in summary
    assert "start-up rate check: warned: rate 10000 Hz" in result.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["timing"]["intervals"] == 200 and metrics["timing"]["missed"] > 0  # the machine did miss
    # counted by the plant itself (its last report's tick and late_ticks), not read off the bag's gaps
    assert metrics["timing"]["published_states"] == 201 and metrics["timing"]["lost_states"] == 0
    timing = read_loop_timing(out / "bag", "/pam", 1e-4)
    data = read_topics(out / "bag", ["/pam/state", "/diagnostics"])
    plant = [{kv.key: kv.value for kv in s.values} for a in data["/diagnostics"].messages for s in a.status]
    assert int([r for r in plant if "late_ticks" in r][-1]["late_ticks"]) == metrics["timing"]["missed"]
    # nothing lost: the plant's rule is the bag's (MISSED_FACTOR periods between states), so the counts agree
    stamps = [stamp_ns(m.header.stamp) for m in data["/pam/state"].messages]
    gaps = sum(b - a > MISSED_FACTOR * 1e5 for a, b in itertools.pairwise(stamps))
    assert timing.missed == metrics["timing"]["missed"] == gaps
    assert analyze.summarize(out / "bag", "/pam")["deadline_misses"] == gaps  # pam-analyze: the same count
    assert metrics["run"]["rate_check"].startswith("warned: rate 10000 Hz")


@pytest.mark.slow
def test_require_rate_exits_2_before_anything_starts(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    result = pam_run(
        *TEN_KHZ, "--require-rate", "--duration", "0.02", "--out", str(out), "--domain-id", str(ros_domain)
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pam-run: error: config key '--require-rate': rate 10000 Hz")
    assert "not started" in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()  # no directory, no node, no bag


def test_the_warning_suggests_only_what_the_run_does_not_do_yet(tmp_path: Path) -> None:
    """--fused (and --rt-priority, where SCHED_FIFO is permitted) already given: not suggested again."""
    from pam_tools.run.cli import parse_args, untried_levers
    from pam_tools.run.plan import plan_run

    def plan(*options: str):
        return plan_run(parse_args([str(RIG), "--out", str(tmp_path / "run"), "--domain-id", "31", *options]))

    plain = [lever.split()[0] for lever in untried_levers(plan("--mode", "realtime", "--layout", "nodes"))]
    assert plain == ["--layout", "--rt-priority", "--fused", "a"]
    both = plan("--mode", "realtime", "--rt-priority", "50", "--fused")
    fifo = any(node.prefix for node in both.nodes)  # chrt permitted here
    expected = ["--layout", "a"] if fifo else ["--layout", "--rt-priority", "a"]
    assert [lever.split()[0] for lever in untried_levers(both)] == expected


def test_a_stray_on_diagnostics_cannot_rewrite_the_plants_count_nor_break_the_summary() -> None:
    """/diagnostics has no provenance: a stray can publish a status with the plant's keys (taken as they come,
    a stray's `late_ticks` 0 / `tick` 1 after the plant's last report would make pam-run print "missed deadlines
    0 of 1" for a run that missed 4372 of 5000; 1e9 would print 20000000 %; '1.5' would end pam-run with a
    traceback, no metrics.json). Counts only grow, so the largest plausible one is the plant's; the bag's stamps
    bound them."""
    period_ns = 1_000_000
    stamps = [k * period_ns for k in range(1000)]
    stamps[500:] = [s + 5 * period_ns for s in stamps[500:]]  # one late tick, 6 periods after the one before
    plant = {"name": "plant_sim", "applied_stale_events": "0", "tick": "999", "late_ticks": "1"}

    def stray(**values: str) -> dict[str, str]:
        return {"name": "plant_sim", "applied_stale_events": "0", "tick": "999", "late_ticks": "1", **values}

    honest = loop_timing(stamps, 1e-3, [plant])
    assert (honest.missed, honest.intervals, honest.lost_states, honest.implausible_reports) == (1, 999, 0, 0)
    for lie in (
        stray(tick="1", late_ticks="0"),  # hides the misses: a smaller, later claim
        stray(late_ticks="998"),  # more misses than the bag's gaps allow
        stray(tick=str(10**30), late_ticks=str(10**30)),
        stray(tick="9" * 5000),  # more digits than int() converts
        stray(late_ticks="-5"),
        stray(late_ticks="1.5"),
        stray(tick="abc"),
        stray(late_ticks="2", tick="1"),  # more late ticks than ticks
        {
            "name": "regulator",
            "stale_events": "x",
            "latency_ms_p50": "nan",
            "latency_ms_p99": "inf",
            "latency_ms_max": "-1",
        },
        {"name": "plant_sim", "applied_stale_events": "1e3"},
    ):
        timing = loop_timing(stamps, 1e-3, [plant, lie])
        assert (timing.missed, timing.intervals, timing.lost_states) == (1, 999, 0), lie
        assert timing.achieved_hz == pytest.approx(999 / 1.004)
        assert math.isnan(timing.latency_ms_p99) and timing.plant_stale_events == 0, lie
        line = timing.line()
        assert "missed deadlines 1 of 999" in line
        assert ("implausible /diagnostics values left out" in line) == (timing.implausible_reports > 0)
    assert loop_timing(stamps, 1e-3, [plant, stray(late_ticks="998")]).implausible_reports == 1


def test_the_achieved_rate_is_the_plants_not_the_bags() -> None:
    """A recorder that fell behind: 600 of 1000 states in 1 s. The plant ran at 1000 Hz, not the bag's 600 Hz."""
    kept = [k * 1_000_000 for k in range(1000) if not 300 <= k < 700]
    plant = {"name": "plant_sim", "applied_stale_events": "0", "tick": "999", "late_ticks": "0"}
    timing = loop_timing(kept, 1e-3, [plant])
    assert timing.achieved_hz == pytest.approx(1000, rel=1e-3) and timing.lost_states == 400
    # a stray's tick cannot claim more states than periods fit in the recorded span
    liar = loop_timing(kept, 1e-3, [plant, {**plant, "tick": "100000"}])
    assert liar.published_states == 1000 and liar.implausible_reports == 1


def test_pam_analyze_counts_misses_at_the_recorded_rate() -> None:
    """pam-analyze's `deadline_misses` is `loop_timing`'s at the run's recorded rate: the median interval of a
    run that missed most periods is no period (a 1 kHz run whose plant counted 4372 missed gives 1329 at the
    median interval)."""
    from pam_tools.bags.analyze import rig_period_s

    assert rig_period_s({"rig_parameters_json": {"rig": {"timing": {"control_rate_hz": 1000}}}}) == 1e-3
    for odd in ({}, {"rig_parameters_json": "x"}, {"rig_parameters_json": {"rig": {"timing": {"control_rate_hz": 0}}}}):
        assert rig_period_s(odd) is None
