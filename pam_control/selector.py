"""The controller selector in front of the regulator: exactly one controller drives it.

Every configured controller may publish setpoints (hot standby, `header.frame_id` = its
name); the selector passes only the active one's. A switch request `name` takes effect at
the next plant tick, `name@t` at the first tick at or after sim time t (deterministic in
lockstep). When the active controller goes stale, the fallback controller takes over if
its own setpoints are fresh; otherwise the regulator's watchdog fails safe.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Selector:
    """Which controller's setpoints reach the regulator; times in s."""

    active: str
    fallback: str = ""
    stale_after_s: float = 0.05
    pending: list[tuple[float, str]] = field(default_factory=list)
    last_seen_s: dict[str, float] = field(default_factory=dict)
    switches: list[tuple[float, str]] = field(default_factory=list)
    started_s: float | None = None  # the first tick: nobody is stale before stale_after_s has passed

    def request(self, command: str, now_s: float) -> None:
        """Queue `name` (next tick) or `name@t`; raises ValueError on a malformed request."""
        name, _, at = command.strip().partition("@")
        if not name:
            raise ValueError(f"switch request {command!r} names no controller")
        when = now_s if not at else float(at)
        self.pending.append((when, name))
        self.pending.sort()

    def tick(self, t_s: float) -> bool:
        """Apply due switches and the fallback at the start of a tick; True if `active` changed."""
        before = self.active
        if self.started_s is None:
            self.started_s = t_s
        while self.pending and self.pending[0][0] <= t_s + 1e-9:
            _, self.active = self.pending.pop(0)
        if self.fallback and self.fallback != self.active and self._stale(self.active, t_s) \
                and not self._stale(self.fallback, t_s):
            self.active = self.fallback
        if self.active != before:
            self.switches.append((t_s, self.active))
            return True
        return False

    def accepts(self, source: str, t_s: float) -> bool:
        """Note that `source` is alive; True if its setpoint is the one to apply."""
        self.last_seen_s[source] = max(self.last_seen_s.get(source, t_s), t_s)
        return not self.active or source == self.active

    def _stale(self, name: str, t_s: float) -> bool:
        seen = self.last_seen_s.get(name, self.started_s if self.started_s is not None else t_s)
        return t_s - seen > self.stale_after_s
