"""Every use of a private rclpy API in pam-rigs, each behind one named function.

Why private at all: the data loop (`pam_ros.data_loop`) waits on the data subscriptions and
timers only and takes every ready message on one wake-up; rclpy's public executor rebuilds
its wait set from every entity of a node and runs one callback per rebuild, two to three
times the CPU per message here (`bench/executor_cost.py`). rclpy has no public wait set, so the loop does
what `rclpy.executors.Executor` does internally (`_wait_for_ready_callbacks`,
`_take_subscription`, `_take_timer`), through the functions below. The recorder and the live
view drain raw messages the same way.

When an rclpy release renames one of these, `test/pam_ros/test_rclpy_private.py` fails and
names the attribute (`check()`, called by `run_nodes` before init, says the same in one line).
Checked against rclpy of ROS 2 Kilted (PyPI wheels, requirements.txt).
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable, Iterator
from typing import Any

from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

# the methods of rclpy's C objects this module relies on, as `check()` verifies them
WAIT_SET_METHODS = ("clear_entities", "add_subscription", "add_timer", "wait", "get_ready_entities")
SUBSCRIPTION_HANDLE_METHODS = ("take_message", "pointer", "__enter__", "__exit__")
TIMER_HANDLE_METHODS = ("call_timer_with_info", "pointer", "__enter__", "__exit__")


class RclpyPrivateApiError(RuntimeError):
    """A private rclpy API this module needs is missing (a new rclpy release): names it."""


def wait_set(context: Context, subscriptions: int, timers: int) -> Any:
    """A C-level wait set for `subscriptions` subscriptions and `timers` timers of `context`.

    Private: `rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet`, the one the
    executor builds each spin; rclpy exposes no public wait set."""
    return _rclpy.WaitSet(subscriptions, 0, timers, 0, 0, 0, context.handle)  # type: ignore[arg-type]  # None only once shut down


def fill_wait_set(wait_set_: Any, subscriptions: list[Subscription], timers: list[Timer]) -> None:
    """Make `wait_set_` (from `wait_set`) wait on exactly these subscriptions and timers.

    Private: `WaitSet.clear_entities/add_subscription/add_timer` of the C wait set."""
    wait_set_.clear_entities()
    for sub in subscriptions:
        wait_set_.add_subscription(sub.handle)
    for timer in timers:
        wait_set_.add_timer(timer.handle)


def hold(entity: Subscription | Timer) -> Any:
    """A context manager that keeps `entity`'s rcl handle alive (raises InvalidHandle once destroyed).

    Private: entering `entity.handle` (the C handle), as the executor does around a wait so that
    a subscription destroyed meanwhile is not freed under it."""
    return entity.handle


def ready_ids(wait_set_: Any, kind: str) -> set[int]:
    """The handle ids (`handle_id`) of the `kind` ("subscription", "timer") entities ready after a wait.

    Private: `WaitSet.get_ready_entities`, as the executor's `_wait_for_ready_callbacks` uses it."""
    return set(wait_set_.get_ready_entities(kind))


def handle_id(entity: Subscription | Timer) -> int:
    """The id a wait set reports a ready subscription or timer by.

    Private: `entity.handle.pointer` (the rcl handle's address); no public equivalent."""
    return entity.handle.pointer


def take_message(subscription: Subscription, raw: bool) -> tuple[Any, Any] | None:
    """One message of `subscription` as `(msg, info)` (`msg` bytes if `raw`), or None if none is queued.

    Private: `Subscription.handle.take_message`, what the executor's `_take_subscription`
    calls; the public API delivers only through an executor callback, one per wake-up."""
    return subscription.handle.take_message(subscription.msg_type, raw)


def take_all(subscription: Subscription, raw: bool = True) -> Iterator[tuple[Any, Any]]:
    """Every message queued on `subscription` now, as `(msg, info)`, its handle held meanwhile.

    Private: `take_message` as above; the recorder and the live view drain raw readers that no
    executor serves with it, one timer wake-up per batch instead of one callback per message."""
    with hold(subscription):
        while (taken := take_message(subscription, raw)) is not None:
            yield taken


def call_timer(timer: Timer) -> None:
    """Mark a ready timer as called (its next period starts); raises TimerCancelledError if cancelled.

    Private: `Timer.handle.call_timer_with_info`, what the executor's `_take_timer` calls before
    the callback; public rclpy does this only inside an executor. (`handle.call_timer` raises a
    bare RCLError on a cancelled timer, which the data loop would take for a failure.)"""
    timer.handle.call_timer_with_info()


def wants_message_info(subscription: Subscription) -> bool:
    """True if the subscription's callback takes `(msg, info)` (the sender's id: the sender and provenance checks).

    Private: `Subscription._callback_type`, which rclpy sets from the callback's signature and
    reads in its executor; there is no public accessor, and re-inspecting the signature
    ourselves could disagree with rclpy's rule."""
    return subscription._callback_type is Subscription.CallbackType.WithMessageInfo


def parameter_overrides(node: Any) -> dict[str, Any]:
    """The parameter overrides of `node` (params files, `-p`, the constructor's): name -> `Parameter`.

    Private: `Node._parameter_overrides`, what `automatically_declare_parameters_from_overrides`
    declares from; rclpy has no public list of the overrides of a node that declared none of them
    (`pam_ros.params.freeze_parameters` declares them read-only, which that option cannot)."""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        raise RclpyPrivateApiError("rclpy.node.Node._parameter_overrides (a dict) is gone")
    return dict(overrides)


class _Allocator(ctypes.Structure):
    _fields_ = [
        ("allocate", ctypes.c_void_p),
        ("deallocate", ctypes.c_void_p),
        ("reallocate", ctypes.c_void_p),
        ("zero_allocate", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
    ]


class _SerializedMessage(ctypes.Structure):
    _fields_ = [
        ("buffer", ctypes.c_void_p),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", _Allocator),
    ]


def serialized_publisher(publisher: Publisher) -> Callable[[bytes], None]:
    """`publish(data)` for serialized `data` on `publisher` that releases the GIL while the middleware
    writes (rclpy's `publish` holds it through the whole write: a send of 10-50 us, and longer whenever
    the writer's lock is taken by the middleware's own threads, which another thread of the process
    that must run on time, the realtime loop, then waits out).

    Private: `Publisher.handle.pointer` (the `rcl_publisher_t *`), called through ctypes, which drops
    the GIL for the call. No use-after-free guard, unlike rclpy's `publish`: only for publishers that
    live as long as the calling thread publishes (the loop's, destroyed after its publishing thread)."""
    pointer = getattr(publisher.handle, "pointer", None)
    if not isinstance(pointer, int):
        raise RclpyPrivateApiError("rclpy Publisher.handle.pointer (an int) is gone")
    publish = _rcl().rcl_publish_serialized_message
    topic = publisher.topic_name

    def send(data: bytes) -> None:
        message = _SerializedMessage(ctypes.cast(ctypes.c_char_p(data), ctypes.c_void_p), len(data), len(data))
        if publish(pointer, ctypes.byref(message), None) != 0:
            raise RuntimeError(f"rcl_publish_serialized_message failed on {topic}")

    return send


@functools.cache
def _rcl() -> ctypes.CDLL:
    """librcl, the one rclpy loaded (the same soname: dlopen returns it)."""
    lib = ctypes.CDLL("librcl.so")
    lib.rcl_publish_serialized_message.restype = ctypes.c_int
    lib.rcl_publish_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.c_void_p]
    return lib


def check() -> None:
    """Raise `RclpyPrivateApiError` naming the first private attribute this rclpy no longer has."""
    if not hasattr(_rclpy, "WaitSet"):
        raise RclpyPrivateApiError("rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet is gone")
    for method in WAIT_SET_METHODS:
        if not hasattr(_rclpy.WaitSet, method):
            raise RclpyPrivateApiError(f"rclpy_implementation.WaitSet.{method} is gone")
    for cls, methods in (("Subscription", SUBSCRIPTION_HANDLE_METHODS), ("Timer", TIMER_HANDLE_METHODS)):
        for method in methods:
            if not hasattr(getattr(_rclpy, cls, None), method):
                raise RclpyPrivateApiError(f"rclpy_implementation.{cls}.{method} (the {cls}.handle) is gone")
    if not hasattr(Subscription, "CallbackType") or not hasattr(Subscription.CallbackType, "WithMessageInfo"):
        raise RclpyPrivateApiError("rclpy.subscription.Subscription.CallbackType.WithMessageInfo is gone")
