"""The data loop serves the data subscriptions and pacing timers of several nodes in one thread,
under the node lock, and stops on its event; everything else (services, other subscriptions)
is the ServiceExecutor's, which in turn never runs a data callback. Real rclpy, in-process."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from pam_ros.data_loop import WAKE_PERIOD_NS, ServiceExecutor, serve_data
from pam_ros.endpoints import data_subscription, wall_timer
from pam_ros.qos import STREAM_QOS

MESSAGES = 200


def wait_until(done: Callable[[], bool], timeout_s: float, spin: Callable[[], None] | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        if spin is not None:
            spin()
        else:
            time.sleep(0.005)
    return True


class Recorder:
    """A callback that records what it got, from which thread, and whether the node lock was held."""

    def __init__(self, lock: threading.Lock | None = None) -> None:
        self.values: list[int] = []
        self.threads: set[int] = set()
        self.lock_held: list[bool] = []
        self.infos: list[dict] = []
        self._lock = lock

    def __call__(self, msg: Int32) -> None:
        self.values.append(msg.data)
        self.threads.add(threading.get_ident())
        self.lock_held.append(self._lock is not None and self._lock.locked())

    def with_info(self, msg: Int32, info: dict) -> None:
        self(msg)
        self.infos.append(info)


def test_one_thread_serves_the_data_of_several_nodes_in_order_and_stops_on_its_event(make_node) -> None:
    lock = threading.Lock()
    controller, regulator, sender = make_node("controller"), make_node("regulator"), make_node("sender")
    state, setpoint, ticks = Recorder(lock), Recorder(lock), Recorder(lock)
    data_subscription(controller, Int32, "/t/state", state)
    data_subscription(regulator, Int32, "/t/setpoint", setpoint.with_info)  # (msg, info) callbacks too
    timer_threads: set[int] = set()

    def tick() -> None:
        timer_threads.add(threading.get_ident())
        ticks.values.append(len(ticks.values))

    wall_timer(regulator, 0.01, tick, data=True)
    plain = Recorder()
    regulator.create_subscription(Int32, "/t/state", plain, STREAM_QOS)  # not a data subscription
    state_pub = sender.create_publisher(Int32, "/t/state", STREAM_QOS)
    setpoint_pub = sender.create_publisher(Int32, "/t/setpoint", STREAM_QOS)
    assert wait_until(
        lambda: state_pub.get_subscription_count() == 2 and setpoint_pub.get_subscription_count() == 1, 5.0
    )
    stop = threading.Event()
    loop = threading.Thread(target=serve_data, args=([controller, regulator, sender], lock, stop), daemon=True)
    loop.start()
    for k in range(MESSAGES):
        state_pub.publish(Int32(data=k))
        setpoint_pub.publish(Int32(data=-k))
    assert wait_until(lambda: len(state.values) == MESSAGES and len(setpoint.values) == MESSAGES, 5.0)
    time.sleep(0.1)
    stop.set()
    stopped = time.monotonic()
    loop.join(timeout=1.0)
    assert not loop.is_alive()
    assert time.monotonic() - stopped < 2 * WAKE_PERIOD_NS / 1e9 + 0.05  # at most one wait period late
    assert state.values == list(range(MESSAGES))  # every message, once, in order
    assert setpoint.values == [-k for k in range(MESSAGES)]
    assert state.threads == setpoint.threads == timer_threads == {loop.ident}  # one thread for all nodes
    assert all(state.lock_held) and all(setpoint.lock_held)  # never concurrent with the executor's callbacks
    assert all(len(info["publisher_gid"]["data"]) > 0 for info in setpoint.infos)
    assert len(ticks.values) >= 5  # a 10 ms data timer over >= 0.1 s
    assert plain.values == []  # the data loop leaves other subscriptions to the executor
    served = len(state.values)
    state_pub.publish(Int32(data=MESSAGES))
    time.sleep(0.1)
    assert len(state.values) == served  # stopped: nothing more is served


def test_the_service_executor_runs_services_and_plain_subscriptions_never_data(make_node, ros_context) -> None:
    lock = threading.Lock()
    node, client_node = make_node("regulator"), make_node("operator")
    data, plain, answered = Recorder(), Recorder(lock), []
    data_subscription(node, Int32, "/t/state", data)
    node.create_subscription(Int32, "/t/state", plain, STREAM_QOS)

    def on_reset(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        answered.append(lock.locked())
        response.success = True
        return response

    node.create_service(Trigger, "/t/reset", on_reset)
    executor = ServiceExecutor(lock, context=ros_context)
    executor.add_node(node)
    publisher = client_node.create_publisher(Int32, "/t/state", STREAM_QOS)
    client = client_node.create_client(Trigger, "/t/reset")
    assert wait_until(lambda: publisher.get_subscription_count() == 2 and client.service_is_ready(), 5.0)
    for k in range(20):
        publisher.publish(Int32(data=k))
    future = client.call_async(Trigger.Request())
    caller = SingleThreadedExecutor(context=ros_context)
    caller.add_node(client_node)

    def spin_both() -> None:
        executor.spin_once(timeout_sec=0.01)
        caller.spin_once(timeout_sec=0.0)

    assert wait_until(lambda: future.done() and len(plain.values) == 20, 5.0, spin_both)
    assert future.result().success
    assert answered == [True]  # the service ran under the node lock
    assert plain.values == list(range(20)) and all(plain.lock_held)
    assert data.values == []  # data callbacks are the data loop's alone
    executor.shutdown()
    caller.shutdown()
