"""How a pam-rigs process runs its nodes: init, spin (data loop + executor), signals, shutdown.

`run_node` / `run_nodes` are the `main()` of every node executable and of `pam_tools.run.compose`.
"""

from __future__ import annotations

import faulthandler
import gc
import inspect
import os
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from pam_interfaces.config import EXECUTOR_ENV, EXECUTORS, ConfigError, check_executor
from pam_ros import rclpy_private
from pam_ros.data_loop import ServiceExecutor, serve_data
from pam_ros.params import parameter

SHUTDOWN_REPORT_S = 8.0  # pam-run escalates to SIGKILL after 10 s
SPIN_POLL_S = 0.1  # the executor thread sees the stop within this (rclpy keeps waiting after a bare wake())

NodeT = TypeVar("NodeT", bound=Node)


@dataclass(frozen=True)
class NodeSpec(Generic[NodeT]):
    """One node of a process: how to build it, when it is done, how to flush it on the way out."""

    make: Callable[[], NodeT]
    finished: Callable[[NodeT], bool] | None = None
    close: Callable[[NodeT], None] | None = None


def run_node(
    make_node: Callable[[], NodeT],
    *,
    finished: Callable[[NodeT], bool] | None = None,
    close: Callable[[NodeT], None] | None = None,
) -> int:
    """Own init, spin and shutdown of one node; SIGINT/SIGTERM end it cleanly (see `run_nodes`)."""
    return run_nodes([NodeSpec(make_node, finished, close)])


def run_nodes(
    specs: list[NodeSpec[Any]],
    more: Callable[[list[Node]], list[NodeSpec[Any]]] | None = None,
    made: Callable[[list[Node]], None] | None = None,
    callbacks_per_s: float | None = None,
) -> int:
    """Run several nodes in this process on one spinner; SIGINT/SIGTERM end them cleanly.

    `more(nodes)`: further nodes that depend on the first ones (the loop process's controllers, one
    per controller its plant node's parameters name), made after them and run alike. `made(nodes)`:
    called once every node is made and its executor chosen, before anything spins. `callbacks_per_s`:
    at most that many executor callbacks (services, lifecycle, timers) a second, the rest wait in the
    middleware's queues: a process whose other thread must run on time (the realtime loop) gives a
    stray's flood of service calls at most that share of its GIL.

    Spinning is in threads (lowest latency measured here), chosen by the parameter `executor`
    (default: `$PAM_EXECUTOR`, else `split`): `split`, the data topics on their own wait loop
    and the rest on a SingleThreadedExecutor (`pam_ros.data_loop`); `events`, all on rclpy's
    C++ `EventsExecutor` (about 10 % less CPU, but its event queue grows without bound when a
    stray floods a topic faster than the process serves it), except in a process whose
    callbacks take message info (every node but the recorder: see `message_info_topics`), which
    spins `split`; `single_threaded`, all on the standard executor. The main thread
    waits for a signal or for any node's `finished`, then runs each `close` (flush, acks) in
    order and exits. A configuration error is one line on stderr, exit 2.
    """
    try:
        rclpy_private.check()
    except rclpy_private.RclpyPrivateApiError as err:
        print(f"error: {err}: this rclpy needs an update of pam_ros/rclpy_private.py", file=sys.stderr)
        return 1
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    nodes: list[Node] = []
    try:
        try:
            specs, kind = _make_nodes(specs, more, made, nodes)
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        spinner = _Spinner(_announce_spinner(kind, nodes), nodes, callbacks_per_s, stop)
        while not stop.wait(0.05):
            if any(s.finished is not None and s.finished(n) for s, n in zip(specs, nodes, strict=True)):
                break
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S)  # a hang in shutdown shows its stacks in the log
        spinner.stop()
        return _close_nodes(specs, nodes, 1 if spinner.errors else 0)
    finally:
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()


def _make_nodes(
    specs: list[NodeSpec[Any]],
    more: Callable[[list[Node]], list[NodeSpec[Any]]] | None,
    made: Callable[[list[Node]], None] | None,
    nodes: list[Node],
) -> tuple[list[NodeSpec[Any]], str]:
    """Make the nodes into `nodes` (so the caller destroys those made if one fails), then `more`'s;
    (every spec, the executor kind the first node's parameter names). Raises ConfigError."""
    specs = list(specs)
    for spec in specs:
        nodes.append(spec.make())
    if more is not None:
        for spec in (extra := more(nodes)):
            nodes.append(spec.make())
        specs += extra
    gc.collect()
    gc.freeze()  # start-up objects out of the collector's way: shorter GC pauses in the loop
    kind = executor_choice(nodes[0])
    if made is not None:
        made(nodes)
    return specs, kind


def _announce_spinner(kind: str, nodes: list[Node]) -> str:
    """The spinner the nodes get (`events` falls back to `split` where callbacks take message info), logged."""
    if kind == "events" and (needs_info := message_info_topics(nodes)):
        kind = "split"  # EventsExecutor cannot serve them (see message_info_topics); said once, in the log
        nodes[0].get_logger().info(
            f"executor 'events': kept the split spinner, the sender checks of {', '.join(needs_info)} take"
            " message info, which rclpy's EventsExecutor fails to deliver (SystemError)"
        )
    nodes[0].get_logger().info(f"spinning {', '.join(n.get_name() for n in nodes)} on '{kind}'")
    # rclpy's first log line in a process maps every loaded module to its file (what its caller
    # lookup runs: `inspect.getframeinfo` -> `inspect.getmodule`, 30-45 ms with a node's ~470
    # modules here); paid inside the loop, it would stall the regulator's first rejected setpoint by
    # 15-30 ms at 1 kHz. Paid here, whatever the log level (the line above is dropped under WARN)
    inspect.getframeinfo(sys._getframe())
    return kind


class _Spinner:
    """The spin threads of `run_nodes`: the executor's and, for `split`, the data loop's; started at once.

    A callback that raises sets `stop` and lands in `errors`."""

    def __init__(self, kind: str, nodes: list[Node], callbacks_per_s: float | None, stop: threading.Event) -> None:
        lock = threading.Lock()
        self.executor = make_executor(kind, lock)
        for node in nodes:
            self.executor.add_node(node)
        self.errors: list[BaseException] = []
        self._executor_stop = threading.Event()
        self._data_stop = threading.Event()
        self._pause_s = 1.0 / callbacks_per_s if callbacks_per_s else 0.0
        self._threads = [threading.Thread(target=_spin, args=(self._spin_executor, stop, self.errors), daemon=True)]
        if kind == "split":
            self._threads.append(
                threading.Thread(
                    target=_spin,
                    args=(lambda: serve_data(nodes, lock, self._data_stop), stop, self.errors),
                    daemon=True,
                )
            )
        for thread in self._threads:
            thread.start()

    def _spin_executor(self) -> None:
        # not `executor.spin()`: rclpy's `Executor.shutdown` destroys the executor's guard condition
        # without waiting for a spin in progress (InvalidHandle in the spin thread, exit 1, under
        # load); this loop ends first, and `shutdown` then runs on an idle executor
        while not self._executor_stop.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=SPIN_POLL_S)  # a guard-only wake does not end a spin_once
            if self._pause_s:
                self._executor_stop.wait(self._pause_s)

    def stop(self) -> None:
        """End both loops, join their threads (2 s each at most), shut the executor down."""
        self._data_stop.set()
        self._executor_stop.set()
        self.executor.wake()  # out of a spin_once that waits for work
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=2.0)


def _close_nodes(specs: list[NodeSpec[Any]], nodes: list[Node], code: int) -> int:
    """Run each spec's `close` in order; the exit code: `code`, else the first node's non-zero `exit_code`."""
    for spec, node in zip(specs, nodes, strict=True):
        if spec.close is not None:
            spec.close(node)
        code = code or int(getattr(node, "exit_code", 0))
    return code


def executor_choice(node: Node) -> str:
    """The node's `executor` parameter (default `$PAM_EXECUTOR`, else `split`), checked against EXECUTORS.

    A bad `$PAM_EXECUTOR` is refused even when the parameter is set (bad input is never silently unused)."""
    env = os.environ.get(EXECUTOR_ENV)
    if env is not None:
        check_executor(env, f"${EXECUTOR_ENV}")
    default = EXECUTORS[0] if env is None else env
    return check_executor(str(parameter(node, "executor", default)), "executor")


def message_info_topics(nodes: list[Node]) -> list[str]:
    """The topics whose subscription callbacks take `(msg, info)` (the sender's id: the sender and
    provenance checks of plant, regulator, reference and controllers), now or, for a lifecycle node
    not configured yet, once it is (its `message_info_later`, e.g. `controller.autostart:=false`).

    rclpy's EventsExecutor of the Kilted wheel raises `SystemError: null argument to internal
    routine` on the first message of such a subscription (measured here, rclpy 9.1.2), which would
    end the node; these nodes keep the split spinner under `executor: events`."""
    now = [s.topic_name for node in nodes for s in node.subscriptions if rclpy_private.wants_message_info(s)]
    return now + [topic for node in nodes for topic in getattr(node, "message_info_later", ())]


def make_executor(kind: str, lock: threading.Lock, context: Context | None = None) -> Executor:
    """The executor of `kind` (see EXECUTORS); `lock` is the node lock the split spinner shares."""
    if kind == "split":
        return ServiceExecutor(lock, context=context)
    if kind == "events":
        # C++ (rclpy.experimental in the Kilted wheel): one callback per event, no wait-set rebuild
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def start_spinning(
    kind: str, nodes: list[Node], stop: threading.Event, context: Context | None = None, poll_s: float = SPIN_POLL_S
) -> tuple[Executor, list[threading.Thread]]:
    """For benches and tests: `nodes` spun in threads the way `run_nodes` spins them (the executor of
    `kind`, and for `split` the data loop beside it), until `stop` is set; the executor and the
    started threads."""
    lock = threading.Lock()
    executor = make_executor(kind, lock, context=context)
    for node in nodes:
        executor.add_node(node)

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=poll_s)

    threads = [threading.Thread(target=spin, daemon=True)]
    if kind == "split":
        threads.append(threading.Thread(target=serve_data, args=(nodes, lock, stop), daemon=True))
    for thread in threads:
        thread.start()
    return executor, threads


def _spin(spin: Callable[[], None], stop: threading.Event, errors: list[BaseException]) -> None:
    try:
        spin()
    except ExternalShutdownException:
        pass
    except Exception as err:  # a callback raised: report it, let main() shut down
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        errors.append(err)
        stop.set()
