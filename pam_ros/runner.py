"""How a pam-rigs process runs its nodes: init, spin (data loop + executor), signals, shutdown.

`run_node` / `run_nodes` are the `main()` of every node executable and of `pam_tools.compose`.
"""

from __future__ import annotations

import faulthandler
import gc
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from pam_interfaces.config import ConfigError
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


def run_nodes(specs: list[NodeSpec[Any]]) -> int:
    """Run several nodes in this process on one spinner; SIGINT/SIGTERM end them cleanly.

    Spinning is in threads (lowest latency measured here): by default the data topics on
    their own wait loop and the rest on a SingleThreadedExecutor (`pam_ros.data_loop`);
    the parameter `executor: single_threaded` puts everything on the standard executor. The
    main thread waits for a signal or for any node's `finished`, then runs each `close`
    (flush, acks) in order and exits. A configuration error is one line on stderr, exit 2.
    """
    try:
        rclpy_private.check()
    except rclpy_private.RclpyPrivateApiError as err:
        print(f"error: {err}: this rclpy needs an update of pam_ros/rclpy_private.py", file=sys.stderr)
        return 1
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    data_stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    nodes: list[Node] = []
    code = 0
    try:
        try:
            for spec in specs:
                nodes.append(spec.make())
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        gc.collect()
        gc.freeze()  # start-up objects out of the collector's way: shorter GC pauses in the loop
        split = str(parameter(nodes[0], "executor", "split")) != "single_threaded"
        lock = threading.Lock()
        executor = ServiceExecutor(lock) if split else SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        errors: list[BaseException] = []
        executor_stop = threading.Event()

        def spin_executor() -> None:
            # not `executor.spin()`: rclpy's `Executor.shutdown` destroys the executor's guard condition
            # without waiting for a spin in progress (InvalidHandle in the spin thread, exit 1: seen once
            # under load); this loop ends first, and `shutdown` then runs on an idle executor
            while not executor_stop.is_set() and executor.context.ok():
                executor.spin_once(timeout_sec=SPIN_POLL_S)  # a guard-only wake does not end a spin_once

        threads = [threading.Thread(target=_spin, args=(spin_executor, stop, errors), daemon=True)]
        if split:
            threads.append(
                threading.Thread(
                    target=_spin, args=(lambda: serve_data(nodes, lock, data_stop), stop, errors), daemon=True
                )
            )
        for thread in threads:
            thread.start()
        while not stop.wait(0.05):
            if any(s.finished is not None and s.finished(n) for s, n in zip(specs, nodes, strict=True)):
                break
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S)  # a hang in shutdown shows its stacks in the log
        data_stop.set()
        executor_stop.set()
        executor.wake()  # out of a spin_once that waits for work
        for thread in threads:
            thread.join(timeout=2.0)
        executor.shutdown(timeout_sec=2.0)
        code = 1 if errors else 0
        for spec, node in zip(specs, nodes, strict=True):
            if spec.close is not None:
                spec.close(node)
            code = code or int(getattr(node, "exit_code", 0))
    finally:
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code


def _spin(spin: Callable[[], None], stop: threading.Event, errors: list[BaseException]) -> None:
    try:
        spin()
    except ExternalShutdownException:
        pass
    except Exception as err:  # a callback raised: report it, let main() shut down
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        errors.append(err)
        stop.set()
