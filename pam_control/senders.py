"""Who may speak for a controller: one publisher per controller name (`header.frame_id`).

A setpoint names its controller only in `header.frame_id`, which any node can write. Without
this check a stray node that copies the active controller's name and stamps its setpoints
just ahead of the regulator's clock (inside the admitted window) drives the rig within the
limits, gets every real setpoint rejected as out of order, and is labelled as the
controller in the bag. So each name is bound to the publisher (its DDS endpoint id) that
first used it; a second publisher claiming a name while the bound one is still in the
graph is a conflict: the commands are ambiguous, and the regulator node fails safe
(latched) naming both. A bound publisher that left the graph (a restarted controller) is
replaced by the new one. ROS 2 without DDS security authenticates nobody: this catches a
second sender, not a sender that is first (see docs/explanation/safety.md).
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field


@dataclass
class SenderBinding:
    """Controller name -> the publisher id allowed to send its setpoints; ids are opaque bytes."""

    bound: dict[str, bytes] = field(default_factory=dict)
    conflicts: int = 0  # setpoints from a second live publisher of a bound name
    rebinds: int = 0  # a bound publisher left the graph and a new one took the name

    def check(self, name: str, sender: bytes, live: Callable[[], Collection[bytes]]) -> bytes | None:
        """None if `sender` may speak for `name`; else the id of the other live publisher bound to it.

        `live()` (the publishers now in the graph) is called only when `sender` is not the bound
        one, so the common case is one dict lookup."""
        owner = self.bound.setdefault(name, sender)
        if owner == sender:
            return None
        if owner not in live():
            self.bound[name] = sender
            self.rebinds += 1
            return None
        self.conflicts += 1
        return owner

    def clear(self) -> None:
        """Forget every binding (after a reset: the next sender of each name binds it again)."""
        self.bound.clear()
