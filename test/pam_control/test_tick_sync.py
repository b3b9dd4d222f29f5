"""The controller's tick synchroniser without DDS: lockstep (exact-time) and realtime (latest)."""

from __future__ import annotations

import random
from typing import Any, Protocol

import pytest

from pam_control.tick_sync import (
    APPLIED,
    KINDS,
    PRESSURE,
    REFERENCE,
    STATE,
    LatestSync,
    LockstepSync,
    TickInputs,
    tick_sync,
)

PERIOD_NS = 10_000_000  # 100 Hz


def tick_messages(k: int) -> list[tuple[str, int, str]]:
    """The four messages that complete tick k: its state, pressure, reference, and applied of k - 1."""
    t = k * PERIOD_NS
    out = [(STATE, t, f"s{k}"), (PRESSURE, t, f"p{k}"), (REFERENCE, t, f"r{k}")]
    if k > 0:
        out.append((APPLIED, t - PERIOD_NS, f"a{k - 1}"))
    return out


def expected(k: int) -> TickInputs:
    return TickInputs(f"s{k}", f"p{k}", f"r{k}", f"a{k - 1}" if k > 0 else None)


class Policy(Protocol):
    def add(self, kind: str, stamp_ns: int, msg: Any) -> TickInputs | None: ...


def feed(sync: Policy, stream: list[tuple[str, int, str]]) -> list[tuple[int, TickInputs]]:
    """(index of the message that released, inputs) for each released tick."""
    return [(i, out) for i, (kind, stamp, msg) in enumerate(stream) if (out := sync.add(kind, stamp, msg)) is not None]


class DictMatching:
    """Plain dict matching per stamp (no release mark): the oracle for 'same inputs'."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.buffers: dict[str, dict[int, str]] = {kind: {} for kind in KINDS}

    def add(self, kind: str, stamp: int, msg: str) -> TickInputs | None:
        self.buffers[kind][stamp] = msg
        return self.try_control(stamp + self.period_ns if kind == APPLIED else stamp)

    def try_control(self, t: int) -> TickInputs | None:
        states, pressures, references, applied = (self.buffers[k] for k in KINDS)
        previous = t - self.period_ns
        if t in states and t in pressures and t in references and (t == 0 or previous in applied):
            out = TickInputs(states.pop(t), pressures.pop(t), references.pop(t), applied.get(previous))
            for buffer in self.buffers.values():
                for stale in [k for k in buffer if k < previous]:
                    del buffer[stale]
            return out
        return None


def test_lockstep_in_order_releases_each_tick_on_its_last_message() -> None:
    sync = LockstepSync(PERIOD_NS)
    stream = [m for k in range(50) for m in tick_messages(k)]
    released = feed(sync, stream)
    assert [out for _, out in released] == [expected(k) for k in range(50)]
    # tick 0 on its 3rd message, tick k > 0 on its 4th: released as soon as complete, never later
    assert [i for i, _ in released] == [2] + [3 + 4 * k - 1 for k in range(1, 50)]
    assert sync.released_ns == 49 * PERIOD_NS
    assert sync.dropped.total == 0
    assert sync.buffered() == {STATE: 0, PRESSURE: 0, REFERENCE: 0, APPLIED: 0}


@pytest.mark.parametrize("seed", range(20))
def test_lockstep_any_arrival_order_within_a_tick_gives_the_same_inputs(seed: int) -> None:
    rng = random.Random(seed)
    stream = []
    for k in range(100):
        messages = tick_messages(k)
        rng.shuffle(messages)
        stream += messages
    released = feed(LockstepSync(PERIOD_NS), stream)
    assert [out for _, out in released] == [expected(k) for k in range(100)]


def interleaved(seed: int, jitter: float, ticks: int = 200) -> list[tuple[str, int, str]]:
    """The streams of `ticks` ticks with each message moved up to `jitter` places (neighbouring ticks mix)."""
    rng = random.Random(seed)
    stream = [m for k in range(ticks) for m in tick_messages(k)]
    return [stream[i] for i in sorted(range(len(stream)), key=lambda i: i + rng.uniform(0, jitter))]


@pytest.mark.parametrize("seed", range(30))
def test_lockstep_equals_the_dict_matching_it_replaces(seed: int) -> None:
    """Streams interleaved across neighbouring ticks: the same inputs as the old matching, message for
    message, released by the same arrival."""
    stream = interleaved(seed, jitter=4.0)
    old_released = feed(DictMatching(PERIOD_NS), stream)
    assert [out.state for _, out in old_released] == [f"s{k}" for k in range(200)]  # a case both must agree on
    assert feed(LockstepSync(PERIOD_NS), stream) == old_released


@pytest.mark.parametrize("seed", range(10))
def test_lockstep_under_heavy_interleaving_ticks_stay_in_order(seed: int) -> None:
    """Ticks complete out of order (up to 12 places): the old matching then ran a late tick after a newer
    one; the synchroniser releases strictly increasing ticks, each with its own messages."""
    sync = LockstepSync(PERIOD_NS)
    released = [out for _, out in feed(sync, interleaved(seed, jitter=12.0))]
    ticks = [int(out.state[1:]) for out in released]
    assert ticks == sorted(set(ticks)) and len(ticks) > 100
    for out, k in zip(released, ticks, strict=True):
        assert (out.state, out.pressure, out.reference) == (f"s{k}", f"p{k}", f"r{k}")
        assert out.applied == (f"a{k - 1}" if k > 0 else None)


def test_lockstep_waits_for_a_missing_applied_and_the_regulators_held_close_releases() -> None:
    sync = LockstepSync(PERIOD_NS)
    assert feed(sync, [m for k in range(3) for m in tick_messages(k)])[-1][1] == expected(2)
    # tick 3: state, pressure, reference come, applied of tick 2 does not (yet)
    assert [sync.add(kind, t, m) for kind, t, m in tick_messages(3) if kind != APPLIED] == [None] * 3
    assert sync.released_ns == 2 * PERIOD_NS
    # the regulator closes tick 2 as held (on the state of tick 3): that applied releases tick 3
    assert sync.add(APPLIED, 2 * PERIOD_NS, "held2") == TickInputs("s3", "p3", "r3", "held2")


def test_lockstep_first_tick_needs_no_applied() -> None:
    sync = LockstepSync(PERIOD_NS)
    assert sync.add(REFERENCE, 0, "r0") is None
    assert sync.add(STATE, 0, "s0") is None
    assert sync.add(PRESSURE, 0, "p0") == TickInputs("s0", "p0", "r0", None)


def test_lockstep_duplicates_replace_before_release_and_are_dropped_after() -> None:
    sync = LockstepSync(PERIOD_NS)
    sync.add(STATE, 0, "s0-first")
    sync.add(STATE, 0, "s0")  # same stream and stamp again: the later one counts
    sync.add(REFERENCE, 0, "r0")
    assert sync.add(PRESSURE, 0, "p0") == expected(0)
    # a full repeat of tick 0 does not run the law a second time
    assert [sync.add(kind, t, m) for kind, t, m in tick_messages(0)] == [None] * 3
    assert sync.dropped.stale == 3
    assert sync.buffered() == {STATE: 0, PRESSURE: 0, REFERENCE: 0, APPLIED: 0}
    # an applied of the released tick is not stale: tick 1 needs it
    assert feed(sync, tick_messages(1)) == [(3, expected(1))]


def test_lockstep_a_late_older_tick_is_never_released_after_a_newer_one() -> None:
    sync = LockstepSync(PERIOD_NS)
    feed(sync, [m for k in range(3) for m in tick_messages(k)])
    sync.add(STATE, 4 * PERIOD_NS, "s4")
    sync.add(PRESSURE, 4 * PERIOD_NS, "p4")
    sync.add(REFERENCE, 4 * PERIOD_NS, "r4")
    assert sync.add(APPLIED, 3 * PERIOD_NS, "a3") == expected(4)  # tick 3 never completed: skipped
    assert feed(sync, tick_messages(3)) == []  # its messages arriving now are stale, the law's time never runs back
    assert sync.dropped.stale == 4


def test_lockstep_a_stamp_far_in_the_future_waits_and_does_not_disturb() -> None:
    sync = LockstepSync(PERIOD_NS)
    far = 10**6 * PERIOD_NS
    assert sync.add(STATE, far, "s-far") is None
    released = feed(sync, [m for k in range(20) for m in tick_messages(k)])
    assert [out for _, out in released] == [expected(k) for k in range(20)]
    assert sync.buffered()[STATE] == 1  # still held for its own tick, not released early
    assert sync.dropped.total == 0


def test_lockstep_memory_is_bounded_and_a_future_flood_cannot_push_out_the_next_ticks() -> None:
    sync = LockstepSync(PERIOD_NS, capacity=50)
    feed(sync, tick_messages(0))
    for i in range(10_000):  # a flood of distinct future stamps on every stream (never forming a tick)
        for j, kind in enumerate(KINDS):
            sync.add(kind, (1_000 + 10 * i + 2 * j) * PERIOD_NS, "junk")
    assert max(sync.buffered().values()) <= 50
    assert sync.dropped.overflow == 4 * (10_000 - 50)
    # the regular ticks still come through, in order, with their own messages
    released = feed(sync, [m for k in range(1, 30) for m in tick_messages(k)])
    assert [out for _, out in released] == [expected(k) for k in range(1, 30)]
    assert max(sync.buffered().values()) <= 50


def test_lockstep_a_stream_that_stops_costs_at_most_capacity() -> None:
    sync = LockstepSync(PERIOD_NS, capacity=100)
    stream = [m for k in range(5_000) for m in tick_messages(k) if m[0] != REFERENCE]  # the reference is gone
    assert feed(sync, stream) == []
    assert sync.buffered() == {STATE: 100, PRESSURE: 100, REFERENCE: 0, APPLIED: 100}
    # the default capacity matches the data topics' reader queue (STREAM_QOS depth)
    from pam_ros.qos import STREAM_QOS

    assert LockstepSync(PERIOD_NS).capacity == STREAM_QOS.depth


def test_lockstep_drops_what_a_release_passes_over() -> None:
    sync = LockstepSync(PERIOD_NS)
    sync.add(STATE, PERIOD_NS, "s1")  # tick 1 never completes (no pressure)
    sync.add(APPLIED, 0, "a0")
    feed(sync, tick_messages(0))
    assert sync.add(APPLIED, PERIOD_NS, "a1") is None
    assert feed(sync, [m for m in tick_messages(2) if m[0] != APPLIED]) == [(2, TickInputs("s2", "p2", "r2", "a1"))]
    assert sync.dropped.expired == 2  # s1 (tick 1 passed over) and a0 (only tick 1 needed it)
    assert sync.buffered() == {STATE: 0, PRESSURE: 0, REFERENCE: 0, APPLIED: 0}


def test_bad_kind_and_bad_period_are_one_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown stream kind 'setpoint'"):
        LockstepSync(PERIOD_NS).add("setpoint", 0, "x")
    with pytest.raises(ValueError, match="unknown stream kind 'setpoint'"):
        LatestSync().add("setpoint", 0, "x")
    with pytest.raises(ValueError, match="period_ns must be > 0"):
        LockstepSync(0)


def test_realtime_runs_on_each_state_with_the_latest_of_the_others() -> None:
    sync = tick_sync(False, PERIOD_NS)
    assert isinstance(sync, LatestSync)
    assert sync.add(STATE, 0, "s0") is None  # no pressure, no reference yet
    sync.add(PRESSURE, 0, "p0")
    assert sync.add(STATE, 1, "s1") is None  # still no reference
    sync.add(REFERENCE, 5, "r5")
    assert sync.add(STATE, 2, "s2") == TickInputs("s2", "p0", "r5", None)  # applied: none yet
    sync.add(APPLIED, 1, "a1")
    sync.add(PRESSURE, 3, "p3")
    sync.add(PRESSURE, 4, "p4")
    assert sync.add(STATE, 3, "s3") == TickInputs("s3", "p4", "r5", "a1")
    assert sync.add(STATE, 4, "s4") == TickInputs("s4", "p4", "r5", "a1")  # every state runs, stamps ignored
    assert sync.add(APPLIED, 9, "a9") is None and sync.add(REFERENCE, 9, "r9") is None  # only a state releases


def test_lockstep_policy_of_the_timing_mode() -> None:
    sync = tick_sync(True, PERIOD_NS, capacity=7)
    assert isinstance(sync, LockstepSync) and sync.period_ns == PERIOD_NS and sync.capacity == 7
