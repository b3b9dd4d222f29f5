"""`ThrottledLog` on a real node's rclpy logger: one line per key and period, the suppressed ones
counted into the next line, every severity from one object, and a suppressed call that never
reaches rclpy's logger nor its caller lookup (rclpy's own throttle runs it on every call)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import pytest

from pam_ros.logs import ThrottledLog


class Clock:
    """A settable clock for the throttle's periods (s)."""

    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def logged_lines(capfd: pytest.CaptureFixture[str], node: str) -> list[str]:
    return [line for line in capfd.readouterr().err.splitlines() if f"[{node}]" in line]


def test_one_line_per_key_and_period_with_the_suppressed_count(
    make_node: Callable[..., Any], capfd: pytest.CaptureFixture[str]
) -> None:
    clock = Clock()
    throttled = ThrottledLog(make_node("throttled").get_logger(), period_s=1.0, clock=clock)
    logged = [throttled.error("rejected", f"rejected setpoint {i}") for i in range(5)]
    assert logged == [True, False, False, False, False]
    assert throttled.warning("late", "late setpoint")  # another key: its own period
    assert throttled.info("switch", "switch requested")  # 3rd severity, same object: rclpy wants one per call site
    lines = logged_lines(capfd, "throttled")
    assert len(lines) == 3, lines
    assert lines[0].startswith("[ERROR]") and lines[0].endswith("rejected setpoint 0")
    assert lines[1].startswith("[WARN]") and lines[2].startswith("[INFO]")
    # a steady flood over 2.5 periods: one line per period, each with the count since the last one
    for step in range(20):
        clock.now_s += 0.125  # exact in binary: the period ends on a step
        throttled.error("rejected", f"rejected setpoint at {step}")
    lines = logged_lines(capfd, "throttled")
    assert [line.rsplit(": ", 1)[1] for line in lines] == [
        "rejected setpoint at 7 (+11 such lines suppressed since the last one)",  # 4 + 7 in the 1st period
        "rejected setpoint at 15 (+7 such lines suppressed since the last one)",
    ], lines


def test_a_suppressed_line_never_reaches_rclpys_logger(make_node: Callable[..., Any]) -> None:
    """Deterministic form of the cost: no call into rclpy's logging, `inspect` or `realpath`."""
    throttled = ThrottledLog(make_node("cost").get_logger())
    throttled.error("k", "first")
    reached: list[str] = []

    def watch(frame: Any, event: str, _arg: Any) -> None:
        where = frame.f_code.co_filename
        if event == "call" and ("rcutils_logger" in where or "inspect" in where or "posixpath" in where):
            reached.append(f"{where}:{frame.f_code.co_name}")

    sys.setprofile(watch)
    try:
        for _ in range(100):
            throttled.error("k", "suppressed")
    finally:
        sys.setprofile(None)
    assert reached == []
    # and the watch can see it: a line that is let through goes through rclpy's caller lookup
    sys.setprofile(watch)
    try:
        throttled.error("other", "logged")
    finally:
        sys.setprofile(None)
    assert any("inspect" in r for r in reached), reached
