"""Log lines of per-message paths, at most one per key and period, at the cost of a clock read.

Why not rclpy's `throttle_duration_sec`: its logger finds its caller (`inspect.getframeinfo` and
`os.path.realpath` on each frame) on every call, suppressed or not: about 200-280 us per call on
a 2-core AMD EPYC (docs/measured.md's machine), as much as delivering a message. A regulator rejecting a burst
of setpoints (a stray, or the queue after a stall) would pay that per message on the control path
(measured: one first-second stall of 15 ms grows to 23 ms by 13 suppressed error lines). Here a
suppressed line costs a dict lookup and a clock read; the first line of a key is logged at once,
as rclpy's throttle does, and the count of lines suppressed since is appended to the next one. A
line that is let through still goes through rclpy's logger (~230 us, once per key and period), so
its file / line / function fields name this module: the key says which kind of line it is. Lines
suppressed after a key's last logged one are not reported at the end: the nodes' /diagnostics
counters are the record of how many messages were refused.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

DEFAULT_PERIOD_S = 1.0


class ThrottledLog:
    """`error` / `warning` / `info` of a node's logger, each key at most once per `period_s`."""

    def __init__(
        self, logger: Any, period_s: float = DEFAULT_PERIOD_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._logger = logger
        self._period_s = period_s
        self._clock = clock
        self._next_s: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def error(self, key: str, text: str) -> bool:
        """Log `text` as an error unless `key` was logged less than a period ago; True if logged."""
        if (line := self._due(key, text)) is None:
            return False
        self._logger.error(line)  # one call site per severity: rclpy refuses a site that changes it
        return True

    def warning(self, key: str, text: str) -> bool:
        if (line := self._due(key, text)) is None:
            return False
        self._logger.warning(line)
        return True

    def info(self, key: str, text: str) -> bool:
        if (line := self._due(key, text)) is None:
            return False
        self._logger.info(line)
        return True

    def _due(self, key: str, text: str) -> str | None:
        """The line to log now for `key` (with the count suppressed since), or None within its period."""
        now = self._clock()
        if now < self._next_s.get(key, 0.0):
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return None
        self._next_s[key] = now + self._period_s
        if skipped := self._suppressed.pop(key, 0):
            return f"{text} (+{skipped} such lines suppressed since the last one)"
        return text
