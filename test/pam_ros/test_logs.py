"""`ThrottledLog` on a real node's rclpy logger: one line per key and period, the suppressed ones
counted into the next line, every severity from one object, and a suppressed call far cheaper
than rclpy's own `throttle_duration_sec` (which inspects its caller on every call)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from pam_ros.logs import ThrottledLog


def test_one_line_per_key_and_period_with_the_suppressed_count(
    make_node: Callable[..., Any], capfd: pytest.CaptureFixture[str]
) -> None:
    throttled = ThrottledLog(make_node("throttled").get_logger(), period_s=0.3)
    logged = [throttled.error("rejected", f"rejected setpoint {i}") for i in range(5)]
    assert logged == [True, False, False, False, False]
    assert throttled.warning("late", "late setpoint")  # another key: its own period
    assert throttled.info("switch", "switch requested")  # 3rd severity, same object: rclpy wants one per call site
    time.sleep(0.35)
    assert throttled.error("rejected", "rejected setpoint 5")
    lines = [line for line in capfd.readouterr().err.splitlines() if "[throttled]" in line]
    assert len(lines) == 4, lines
    assert lines[0].startswith("[ERROR]") and lines[0].endswith("rejected setpoint 0")
    assert lines[1].startswith("[WARN]") and lines[2].startswith("[INFO]")
    assert lines[3].endswith("rejected setpoint 5 (4 more like it since the last such line)")


def test_a_suppressed_line_costs_a_fraction_of_rclpys_throttle(make_node: Callable[..., Any]) -> None:
    logger = make_node("cost").get_logger()
    throttled = ThrottledLog(logger)
    throttled.error("k", "first")
    logger.error("first", throttle_duration_sec=60.0)

    def per_call_s(call: Callable[[], object], n: int = 300) -> float:
        started = time.perf_counter()
        for _ in range(n):
            call()
        return (time.perf_counter() - started) / n

    ours = min(per_call_s(lambda: throttled.error("k", "suppressed")) for _ in range(3))
    rclpys = min(per_call_s(lambda: logger.error("suppressed", throttle_duration_sec=60.0)) for _ in range(3))
    # 1-2 us against about 200 us on the 2-core AMD EPYC; a factor of 10 holds on any machine that runs
    # both in the same minute, and fails if ours ever walks the stack as rclpy's does
    assert ours * 10 < rclpys, (ours, rclpys)
