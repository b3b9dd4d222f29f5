"""A loop run judged on the loop's own count too: a stray's messages in the bag under the regulator's
name, or periods the loop passed over (stalled), cannot make a run that did not control pass."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pam_loop.cycle import LOOP_REPORT
from pam_tools.run.cli import loop_verdict, parse_args
from pam_tools.run.plan import plan_run

RIG = Path(__file__).resolve().parents[2] / "config" / "single_pam.yaml"


def plan_with_report(tmp_path: Path, report: object, *options: str):
    plan = plan_run(parse_args([str(RIG), "--mode", "realtime", "--out", str(tmp_path / "run"), *options]))
    plan.out.mkdir(parents=True)
    (plan.out / LOOP_REPORT).write_text(json.dumps(report))
    return plan


def test_a_run_the_loop_drove_passes(tmp_path: Path) -> None:
    plan = plan_with_report(tmp_path, {"ticks": 1001, "skipped_periods": 0, "ticks_by_source": {"pid": 1001}})
    assert loop_verdict(plan) == 0


def test_periods_the_loop_passed_over_count_against_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SIGSTOPped 9 s with a 10 s stall limit: 701 ticks, every one pid's, but 9000 periods nobody drove."""
    report = {"ticks": 701, "skipped_periods": 9000, "ticks_by_source": {"pid": 701}}
    assert loop_verdict(plan_with_report(tmp_path, report)) == 1
    assert "drove 7.2 % of its 9701 periods" in capsys.readouterr().err


def test_the_watchdog_and_stops_count_against_it_and_the_flag_accepts_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = {
        "ticks": 1000,
        "skipped_periods": 0,
        "ticks_by_source": {"pid": 900, "watchdog": 60, "emergency_stop": 40},
    }
    assert loop_verdict(plan_with_report(tmp_path / "a", report)) == 1
    err = capsys.readouterr().err
    assert "drove 90.0 %" in err and "emergency_stop 40, watchdog 60" in err
    assert loop_verdict(plan_with_report(tmp_path / "b", report, "--min-controlled", "0")) == 0


@pytest.mark.parametrize("report", [None, {"ticks": "x"}, {"ticks": 1, "skipped_periods": 0}, []])
def test_a_missing_or_broken_report_fails_the_run(tmp_path: Path, report: object) -> None:
    plan = plan_with_report(tmp_path, report)
    if report is None:
        (plan.out / LOOP_REPORT).unlink()
    assert loop_verdict(plan) == 1
