"""How a node spins: its data topics on a lean wait loop, everything else on rclpy's executor.

Why: rclpy's executor rebuilds its wait set from every entity of a node (parameter and
lifecycle services, QoS event handlers, timers, guard conditions) and runs one callback per
rebuild. Measured on this 2-core machine (`bench/executor_cost.py`): about 350 us of CPU
per JointState received that way, about 120 us with a wait set that holds only the data
subscriptions and takes every ready message on one wake-up. In lockstep the five processes
of a run are CPU-bound, so this is the largest cost of a control period.

Data subscriptions (state, pressures, reference, setpoints, emergency stop) and the timers
that pace the loop in realtime (plant tick, regulator watchdog; the plant's publisher check) are created in a
`DataCallbackGroup`. `serve_data` runs them from their own wait set in one thread;
`ServiceExecutor` (a SingleThreadedExecutor) runs everything else in another. One lock is
held around every callback of both, so node code never runs concurrently with itself: a
node is written as if single-threaded, exactly as under the standard executor.
"""

from __future__ import annotations

import threading
from contextlib import ExitStack
from typing import Any

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle, TimerCancelledError
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from pam_ros import rclpy_private

WAKE_PERIOD_NS = 50_000_000  # the data loop re-reads the node's subscriptions at least this often
# Messages taken per ready subscription on one wake-up, at most; then the loop waits again (at
# once, as the subscriptions are still ready) and serves the timers that came due. Without a bound
# a stray node flooding any data topic (setpoints of a foreign name, 13k/s from one Python process)
# keeps the queue from ever emptying and no timer runs while it lasts: neither the regulator's
# watchdog nor, in the fused rig side, the plant's tick and its own stale watch, so a killed
# controller would not go safe within 2 periods (test/test_review_fused_rate.py). A normal period
# puts one or two messages in each queue, far below this.
DRAIN_ROUNDS_MAX = 8


class DataCallbackGroup(MutuallyExclusiveCallbackGroup):
    """Marks the subscriptions the data loop serves; under any other executor it is a plain group."""


class _LockedTask:
    """An executor task run while holding the node lock."""

    def __init__(self, task: Any, lock: threading.Lock) -> None:
        self._task = task
        self._lock = lock

    def __call__(self) -> None:
        with self._lock:
            self._task()

    def exception(self) -> BaseException | None:
        return self._task.exception()

    def result(self) -> Any:
        return self._task.result()


class ServiceExecutor(SingleThreadedExecutor):
    """SingleThreadedExecutor for everything but the data subscriptions; callbacks hold `lock`."""

    def __init__(self, lock: threading.Lock, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        self._lock = lock

    def can_execute(self, entity: Any) -> bool:
        return not isinstance(entity.callback_group, DataCallbackGroup) and super().can_execute(entity)

    def wait_for_ready_callbacks(self, *args: Any, **kwargs: Any) -> tuple[Any, Any, Any]:
        task, entity, node = super().wait_for_ready_callbacks(*args, **kwargs)
        return _LockedTask(task, self._lock), entity, node


def data_subscriptions(nodes: list[Node]) -> list[Subscription[Any]]:
    """The nodes' subscriptions in a DataCallbackGroup, in creation order."""
    return [s for node in nodes for s in node.subscriptions if isinstance(s.callback_group, DataCallbackGroup)]


def data_timers(nodes: list[Node]) -> list[Timer]:
    """The nodes' timers in a DataCallbackGroup (realtime ticks, the regulator's watchdog)."""
    return [t for node in nodes for t in node.timers if isinstance(t.callback_group, DataCallbackGroup)]


def serve_data(nodes: list[Node], lock: threading.Lock, stop: threading.Event) -> None:
    """Until `stop`: wait on the data subscriptions and timers only; run every ready one.

    `nodes` share one context (one process). Ready subscriptions are taken from in turn, one
    message each, until all are empty (at most DRAIN_ROUNDS_MAX each, then the timers that came
    due run: a flood never starves them), so messages that arrived together are delivered in
    about their arrival order.
    """
    wait_set = None
    capacity = (0, 0)
    while not stop.is_set():
        subs, timers = data_subscriptions(nodes), data_timers(nodes)
        if not subs and not timers:
            stop.wait(WAKE_PERIOD_NS / 1e9)
            continue
        if wait_set is None or (len(subs), len(timers)) != capacity:
            capacity = (len(subs), len(timers))
            wait_set = rclpy_private.wait_set(nodes[0].context, len(subs), len(timers))
        with ExitStack() as in_use:  # an entity destroyed meanwhile stays valid until we exit
            live_subs = [s for s in subs if _enter(in_use, s)]
            live_timers = [t for t in timers if _enter(in_use, t)]
            rclpy_private.fill_wait_set(wait_set, live_subs, live_timers)
            wait_set.wait(WAKE_PERIOD_NS)
            ready_timers = rclpy_private.ready_ids(wait_set, "timer")
            ready_subs = rclpy_private.ready_ids(wait_set, "subscription")
            with lock:
                _run_ready_timers(live_timers, ready_timers)
                _drain([s for s in live_subs if rclpy_private.handle_id(s) in ready_subs])


def _run_ready_timers(timers: list[Timer], ready: set[int]) -> None:
    """Call every timer whose handle id is in `ready` (a timer cancelled since the wait is skipped)."""
    for timer in timers:
        if rclpy_private.handle_id(timer) in ready:
            try:
                rclpy_private.call_timer(timer)
            except TimerCancelledError:
                continue
            timer.callback()  # type: ignore[call-arg, misc]  # wall_timer's: set, no TimerInfo


def _drain(pending: list[Subscription[Any]]) -> None:
    """Take one message from each ready subscription in turn until all are empty, DRAIN_ROUNDS_MAX rounds at most."""
    rounds = 0
    while pending and rounds < DRAIN_ROUNDS_MAX:
        rounds += 1
        still = []
        for sub in pending:
            taken = rclpy_private.take_message(sub, sub.raw)
            if taken is not None:
                if rclpy_private.wants_message_info(sub):
                    sub.callback(*taken)  # type: ignore[call-arg]  # (msg, info): the sender's id (sender checks)
                else:
                    sub.callback(taken[0])  # type: ignore[call-arg]  # message only, as _callback_type says
                still.append(sub)
        pending = still


def _enter(stack: ExitStack, entity: Subscription[Any] | Timer) -> bool:
    """Hold the entity's handle for this wait; False if it was destroyed since it was listed."""
    try:
        stack.enter_context(rclpy_private.hold(entity))
    except InvalidHandle:
        return False
    return True
