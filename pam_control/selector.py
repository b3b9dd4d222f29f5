"""The controller selector in front of the regulator: exactly one controller drives it.

Every configured controller may publish setpoints (hot standby, `header.frame_id` = its
name); the selector passes only the active one's. A switch request `name` takes effect at
the next plant tick, `name@t` at the first tick at or after sim time t (deterministic in
lockstep). When the active controller goes stale, the fallback controller takes over if
its own setpoints are fresh; otherwise the regulator's watchdog fails safe.

Only controllers the run knows (`known`: its controller, standby list, fallback) can
become active; requests are bounded in length and their times must be finite and >= 0,
so no message can make an unknown name active or block later switches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MAX_REQUEST_CHARS = 128  # a controller block name plus `@t`; longer is refused unread
MAX_PENDING = 64  # queued switch requests; more are refused (a flood cannot grow memory)


@dataclass
class Selector:
    """Which controller's setpoints reach the regulator; times in s."""

    active: str
    fallback: str = ""
    stale_after_s: float = 0.05
    known: frozenset[str] = frozenset()  # besides `active` and `fallback`, who may become active
    pending: list[tuple[float, str]] = field(default_factory=list)
    last_seen_s: dict[str, float] = field(default_factory=dict)
    switches: list[tuple[float, str]] = field(default_factory=list)
    started_s: float | None = None  # the first tick: nobody is stale before stale_after_s has passed

    def __post_init__(self) -> None:
        self.known = frozenset({*self.known, self.active, self.fallback} - {""})

    def request(self, command: str, now_s: float) -> tuple[float, str]:
        """Queue `name` (next tick) or `name@t`; the queued (time, name); ValueError if refused."""
        if len(command) > MAX_REQUEST_CHARS:
            raise ValueError(f"switch request of {len(command)} characters (at most {MAX_REQUEST_CHARS})")
        name, _, at = command.strip().partition("@")
        if not name:
            raise ValueError(f"switch request {command!r} names no controller")
        if name not in self.known:
            raise ValueError(
                f"switch request {command!r}: {name!r} is not a controller of this run "
                f"({', '.join(sorted(self.known))})"
            )
        try:
            when = now_s if not at else float(at)
        except ValueError:
            raise ValueError(f"switch request {command!r}: {at!r} is not a time in s") from None
        if not math.isfinite(when) or when < 0.0:
            raise ValueError(f"switch request {command!r}: the time must be finite and >= 0 s")
        if len(self.pending) >= MAX_PENDING:
            if when >= self.pending[-1][0]:
                raise ValueError(f"switch request {command!r}: {MAX_PENDING} requests already queued")
            # full of later requests (a stray's `name@1e9` flood): the latest gives way, so an earlier
            # request, an operator's switch now among them, always gets in
            self.pending.pop()
        self.pending.append((when, name))
        self.pending.sort()
        return when, name

    def tick(self, t_s: float) -> bool:
        """Apply due switches and the fallback at the start of a tick; True if `active` changed."""
        before = self.active
        if self.started_s is None:
            self.started_s = t_s
        while self.pending and self.pending[0][0] <= t_s + 1e-9:
            _, self.active = self.pending.pop(0)
            # a controller switched to gets its stale limit from the switch: before its first setpoint
            # it is not stale for having been idle (the fallback took the tick before it could speak)
            self.last_seen_s[self.active] = max(self.last_seen_s.get(self.active, t_s), t_s)
        if (
            self.fallback
            and self.fallback != self.active
            and self._stale(self.active, t_s)
            and not self._stale(self.fallback, t_s)
        ):
            self.active = self.fallback
        if self.active != before:
            self.switches.append((t_s, self.active))
            return True
        return False

    def accepts(self, source: str, t_s: float) -> bool:
        """Note that `source` (a known controller) is alive; True if its setpoint is the one to apply."""
        if source not in self.known:
            return False
        self.last_seen_s[source] = max(self.last_seen_s.get(source, t_s), t_s)
        return source == self.active

    def _stale(self, name: str, t_s: float) -> bool:
        seen = self.last_seen_s.get(name, self.started_s if self.started_s is not None else t_s)
        return t_s - seen > self.stale_after_s + 1e-6  # stamps are ns as float s: 1.21 - 1.20 > 0.01
