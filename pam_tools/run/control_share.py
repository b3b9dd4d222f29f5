"""Who drove a run: the share of its steady-state ticks that its own controllers drove.

A tick is a recorded plant state (`state`). Its driver is the `header.frame_id` of the applied
pressure the plant applies at it. Lockstep: the applied pressure stamped with the tick (the plant
waits for it; the regulator publishes exactly one per tick). Realtime: the plant applies at its sample
what came before it, so the latest applied pressure stamped strictly before the state's stamp: a
controller's answer to an earlier state (a setpoint carries the stamp of the state it answers), or
the regulator's own pressure (stamped with its wall time when published) if that came after it. The
regulator names its own pressures `watchdog` (no fresh command: the safe or held pressure), `held` (a
tick the active controller missed, or a refused setpoint) and `emergency_stop`; every other name is
a controller's.

The run's controllers are the ones it was started to run: `--controller`, the `--standby` ones and
the `--switch` targets, never the `--fallback` (a fallback that drives is a failure handled well,
not the run's control). Steady state runs from the first tick a run controller drove through the
last recorded state; a run whose controllers never drove has share 0 over all its ticks.

Start-up delay: from the first recorded state to the first applied pressure a run controller drove,
on the bag's log times (the recorder's clock: in lockstep the header stamps, i.e. sim time; in
realtime the wall time at which the recorder received each message). Pure apart from `read_control_share`,
which reads a bag (rosbags, no rclpy).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

REGULATOR_SOURCES = ("watchdog", "held", "emergency_stop")
# `other`: a source that is no run controller's, the regulator's or the fallback's; `none`: no applied pressure
# yet at the tick (possible only in a run whose controllers never drove)
CATEGORIES = ("controlled", *REGULATOR_SOURCES, "fallback", "other", "none")
DEFAULT_MIN_CONTROLLED_PCT = 99.0


class Applied(NamedTuple):
    """One `pressure/applied` message: its header stamp, its log time in the bag, its source (frame_id)."""

    stamp_ns: int
    log_ns: int
    source: str


@dataclass(frozen=True)
class ControlShare:
    """Who drove the steady-state ticks of a run (see the module docstring)."""

    ticks: int  # steady-state ticks (recorded states from the first controlled one)
    counts: Mapping[str, int]  # CATEGORIES -> steady-state ticks
    by_source: Mapping[str, int] = field(default_factory=dict)  # frame_id -> steady-state ticks
    startup_delay_s: float | None = None  # first state to the first controlled applied pressure (log times)
    first_controlled_log_ns: int | None = None  # log time of that applied pressure
    first_state_log_ns: int | None = None  # log time of the first recorded state

    @property
    def controlled(self) -> int:
        return self.counts["controlled"]

    @property
    def controlled_pct(self) -> float:
        """Percent of the steady-state ticks a run controller drove (0 for a run without ticks)."""
        return 100.0 * self.controlled / self.ticks if self.ticks else 0.0

    def others(self) -> str:
        """The other drivers with their tick counts, e.g. `watchdog 2803, held 0, emergency_stop 0, fallback 0`."""
        shown = [c for c in CATEGORIES[1:] if c not in ("other", "none") or self.counts[c]]
        return ", ".join(f"{c} {self.counts[c]}" for c in shown)

    def verdict(self, controllers: Sequence[str], min_pct: float) -> str | None:
        """The one-line failure when the share is below `min_pct` percent, else None."""
        if self.controlled_pct >= min_pct:
            return None
        names = ", ".join(controllers)
        who = f"the controller {names}" if len(controllers) == 1 else f"the controllers {names}"
        return (
            f"{who} drove {self.controlled_pct:.1f} % of the {self.ticks} steady-state ticks ({self.others()}): "
            f"below {min_pct:g} %"
        )


def category(source: str, controllers: Collection[str] | None, fallback: str) -> str:
    """The driver category of one applied pressure's source. `controllers` None: any controller name counts."""
    if source in REGULATOR_SOURCES:
        return source
    if fallback and source == fallback:
        return "fallback"
    if controllers is None or source in controllers:
        return "controlled"
    return "other"


def control_share(
    state_stamps_ns: Sequence[int],
    state_log_ns: Sequence[int],
    applied: Sequence[Applied],
    controllers: Collection[str] | None,
    fallback: str = "",
    realtime: bool = False,
) -> ControlShare:
    """Who drove each steady-state tick (pure; see the module docstring for the rule).

    `state_*`: the recorded states' header stamps and log times, in recording order; `applied`: every
    recorded applied pressure; `controllers`: the run's controllers (None: every name that is neither
    the regulator's nor `fallback`); `realtime`: the plant applies what was stamped before its tick
    (else: what was stamped with it)."""
    order = np.argsort(np.asarray(state_stamps_ns, dtype=np.int64), kind="stable")
    stamps = np.asarray(state_stamps_ns, dtype=np.int64)[order]
    by_stamp = sorted(applied, key=lambda a: a.stamp_ns)  # stable: equal stamps keep recording order
    applied_stamps = np.array([a.stamp_ns for a in by_stamp], dtype=np.int64)
    # the latest stamped before each tick (realtime), at or before it (lockstep)
    index = np.searchsorted(applied_stamps, stamps, side="left" if realtime else "right") - 1
    sources = [by_stamp[i].source if i >= 0 else None for i in index]
    kinds = ["none" if s is None else category(s, controllers, fallback) for s in sources]
    start = next((k for k, kind in enumerate(kinds) if kind == "controlled"), 0)
    steady = kinds[start:]
    counts = Counter(steady)
    first = next((a for a in applied if category(a.source, controllers, fallback) == "controlled"), None)
    first_state = min(state_log_ns) if len(state_log_ns) else None
    delay = None if first is None or first_state is None else (first.log_ns - first_state) / 1e9
    return ControlShare(
        ticks=len(steady),
        counts={c: counts.get(c, 0) for c in CATEGORIES},
        by_source=dict(Counter("(none)" if s is None else s for s in sources[start:])),
        startup_delay_s=delay,
        first_controlled_log_ns=None if first is None else first.log_ns,
        first_state_log_ns=first_state,
    )


def switch_targets(schedule: Sequence[str]) -> list[str]:
    """The controller names of `--switch NAME@T` requests."""
    return [request.rsplit("@", 1)[0] for request in schedule if request]


def run_controllers(controller: str, standby: Sequence[str], switches: Sequence[str], fallback: str) -> list[str]:
    """The run's own controllers: the active one, the standby ones and the switch targets, less the fallback."""
    names = [controller, *standby, *switch_targets(switches)]
    return [n for n in dict.fromkeys(names) if n and n != fallback]


def context_controllers(context: Mapping[str, Any]) -> tuple[list[str] | None, str]:
    """(run controllers, fallback) from a pam-rigs bag's recorded context; (None, '') where it is not recorded."""
    controller = context.get("controller")
    if not isinstance(controller, str) or not controller:
        return None, ""
    run_parameters = context.get("run_parameters_json")
    fallback = run_parameters.get("selector.fallback", "") if isinstance(run_parameters, Mapping) else ""
    fallback = fallback if isinstance(fallback, str) else ""
    standby = str(context.get("standby", "")).split(",")
    switches = str(context.get("switch_schedule", "")).split(",")
    return run_controllers(controller, standby, switches, fallback), fallback


def read_control_share(
    bag: str | Path, namespace: str, controllers: Collection[str] | None, fallback: str = "", realtime: bool = False
) -> ControlShare:
    """`control_share` of a recorded run: its states and applied pressures, read from the bag."""
    from pam_interfaces import messages, topics
    from pam_tools.bags.bag import Series, read_topics

    state_topic, applied_topic = topics.resolve(namespace, topics.STATE), topics.resolve(namespace, topics.APPLIED)
    data = read_topics(bag, [state_topic, applied_topic])
    states, applied = data.get(state_topic, Series([], [])), data.get(applied_topic, Series([], []))
    return control_share(
        [messages.stamp_ns(m.header.stamp) for m in states.messages],
        states.times_ns,
        [
            Applied(messages.stamp_ns(m.header.stamp), t, m.header.frame_id)
            for t, m in zip(applied.times_ns, applied.messages, strict=True)
        ],
        controllers,
        fallback,
        realtime,
    )
