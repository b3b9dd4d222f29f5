"""The loop thread's clock and the gate of the publishing thread, on a fake clock."""

from __future__ import annotations

from pam_loop.pacing import LoopGate, Pacer, TickTiming


class FakeClock:
    def __init__(self) -> None:
        self.now = 0
        self.slept: list[float] = []

    def __call__(self) -> int:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += round(s * 1e9)


def test_the_pacer_keeps_a_grid_and_skips_the_deadlines_an_overrun_missed() -> None:
    clock = FakeClock()
    pacer = Pacer(1_000_000, clock, clock.sleep)
    pacer.start()
    clock.now += 300_000  # a tick of 0.3 ms
    pacer.wait()
    assert clock.now == 1_000_000 and pacer.skipped == 0  # slept to the grid, not a period from now
    clock.now += 3_400_000  # an overrun of 3.4 periods
    pacer.wait()
    # the 2 ms deadline is this late tick's, 3 and 4 ms are passed over: the next one on the grid, no burst
    assert pacer.skipped == 2 and pacer.next_ns == 5_000_000
    assert clock.now == 4_400_000  # no sleep: it was late


def test_tick_timing_counts_samples_more_than_one_and_a_half_periods_apart() -> None:
    timing = TickTiming(1_000_000)
    for stamp in (0, 1_000_000, 2_400_000, 4_000_000, 5_000_000):
        timing.record(stamp, 50_000)
    assert (timing.ticks, timing.late_ticks, timing.worst_gap_ns) == (5, 1, 1_600_000)
    assert timing.take_latency_ms() == [0.05] * 5 and timing.take_latency_ms() == []


def test_the_gate_holds_work_back_near_the_loops_wake_up_and_while_it_runs() -> None:
    clock = FakeClock()
    gate = LoopGate(150_000, 2_000_000, clock, clock.sleep)

    def loop_ticks_meanwhile(s: float) -> None:  # the loop wakes at 1 ms, ticks, sleeps to 2 ms
        clock.sleep(s)
        if clock.now >= 1_000_000:
            gate.sleeping(2_000_000)

    gate.sleep = loop_ticks_meanwhile
    gate.sleeping(1_000_000)
    clock.now = 500_000
    gate.wait_turn()
    assert clock.slept == []  # 0.5 ms before the wake-up: at once
    clock.now = 900_000
    gate.wait_turn()  # 0.1 ms before it: past the wake-up and the tick's margin, then its turn
    assert clock.now == 1_150_000 and gate.waited == 1
    gate.sleep = clock.sleep
    gate.awake()
    started = clock.now
    gate.wait_turn()  # a loop that stays busy (an overrun) holds it back at most max_wait_ns
    assert 2_000_000 <= clock.now - started <= 2_150_000
