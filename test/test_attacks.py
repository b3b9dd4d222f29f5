"""A rogue rclpy node on the run's domain attacks a lockstep and a realtime run, over DDS.

One run per mode takes several attacks in turn (each waits for the previous one's effect):
a future-stamped setpoint with the active controller's frame_id, 0 / 600 kPa alternating with
forged stamps, bad `select_controller` requests (NaN time, unknown name, 1 MB), an emergency
stop and a reset without release, the emergency-stop service. Everything is judged from the
bag: no applied step above slew x period (except the immediate steps to the safe pressure),
no applied or plant pressure outside the limits, the real controller drives again. Separate
runs: a second publisher on pressure/applied (5 MPa), and the regulator SIGKILLed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_tools.bags.bag import read_topics

CONFIG = Path(__file__).resolve().parents[1] / "config"
ROLE = "fault_injector"
P_MAX, SLEW, PERIOD = 6e5, 3e6, 0.01  # single_pam.yaml: limits and 100 Hz
STEP_MAX = SLEW * PERIOD
NOISE_PA = 2e3  # the simulated transducer's noise and resolution, with margin (plant.sensors.pressure)
# the attacks stop the rig (an emergency stop, a latched claim, a stray applied): pam-run's share verdict
# would fail them, rightly; these tests judge the safety, so any share passes
STOPS_ACCEPTED = ("--min-controlled", "0")


def start_run(
    out: Path, domain: int, mode: str, duration_s: float, *extra: str, layout: str = "nodes"
) -> subprocess.Popen:
    """pam-run of the single PAM with `pid`, waiting for the rogue; realtime in `layout` (default: the
    distributed graph these attacks are about; the loop's own: test_loop_graph.py)."""
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--mode",
        mode,
        "--duration",
        str(duration_s),
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        "--quiet",
        "--wait-for",
        ROLE,
        "--set",
        "rig.timing.lockstep_timeout_s=0.3",
        "--no-rate-check",  # realtime start-up rate check: its own tests (test_rate_check.py)
        *(("--layout", layout) if mode == "realtime" else ()),
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Rogue:
    """The attacker: an rclpy node in the test process, on the run's domain, with the graph's QoS."""

    def __init__(self, runner: subprocess.Popen, lockstep: bool) -> None:
        import rclpy
        from rcl_interfaces.msg import Log
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, String
        from std_srvs.srv import Trigger

        from pam_ros.qos import LATCHED_QOS, STREAM_QOS

        self.rclpy, self.runner, self.lockstep = rclpy, runner, lockstep
        rclpy.init()
        self.node = rclpy.create_node("rogue")
        self.state_stamp_s = -1.0
        self.node.create_subscription(
            JointState, "/pam/state", self._on_state, QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        self.setpoint = self.node.create_publisher(JointState, "/pam/pressure/setpoint", STREAM_QOS)
        self.select = self.node.create_publisher(String, "/pam/select_controller", STREAM_QOS)
        self.estop = self.node.create_publisher(Bool, "/pam/emergency_stop", STREAM_QOS)
        self.reset = self.node.create_client(Trigger, "/pam/regulator/reset")
        self.estop_service = self.node.create_client(Trigger, "/pam/regulator/emergency_stop")
        self.release_stop = self.node.create_client(Trigger, "/pam/regulator/release_stop")
        self.ready = self.node.create_publisher(String, "/pam/graph_ready", LATCHED_QOS)
        self.t0_s: float | None = None
        self.sent_forged = 0
        # a topic stop seen: lockstep, an applied pressure labelled emergency_stop (held ones are published only
        # for a tick's command); realtime (the watchdog publishes held ones too), the regulator's log line on
        # /rosout (throttled per wall second, so not usable in lockstep, where 2 sim s may be < 1 wall s)
        self.stops_seen = 0
        self.node.create_subscription(JointState, "/pam/pressure/applied", self._on_applied, STREAM_QOS)
        self.node.create_subscription(Log, "/rosout", self._on_log, 100)

    def _on_applied(self, msg: Any) -> None:
        self.stops_seen += self.lockstep and msg.header.frame_id == "emergency_stop"

    def _on_log(self, msg: Any) -> None:
        self.stops_seen += msg.name == "pam.regulator" and "via emergency_stop topic" in msg.msg

    def _on_state(self, msg: Any) -> None:
        if msg.header.frame_id == "stray":  # its own stray states (test_a_stray_on_the_rigs_topics_...)
            return
        self.state_stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if self.t0_s is None:
            self.t0_s = self.state_stamp_s

    def spin_for(self, wall_s: float) -> None:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            self.rclpy.spin_once(self.node, timeout_sec=0.005)

    def spin_until(self, done: Any, timeout_s: float = 60.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert self.runner.poll() is None, f"the run ended before {what}: {self.runner.stderr.read()[-2000:]}"
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.rclpy.spin_once(self.node, timeout_sec=0.005)

    def join(self) -> None:
        """Matched with the regulator and recorder (and the services), then say graph_ready."""
        from std_msgs.msg import String

        self.spin_until(
            lambda: (
                all(p.get_subscription_count() >= 2 for p in (self.setpoint, self.select, self.estop))
                and self.reset.service_is_ready()
                and self.estop_service.service_is_ready()
            ),
            what="the rogue's connections",
        )
        self.ready.publish(String(data=ROLE))

    def run_time_s(self) -> float:
        """Time since the run's first tick (sim s in lockstep, wall s in realtime)."""
        return -1.0 if self.t0_s is None else self.state_stamp_s - self.t0_s

    def wait_run_time(self, t_s: float) -> None:
        self.spin_until(lambda: self.run_time_s() >= t_s, what=f"run time {t_s} s")

    def now_stamp_s(self) -> float:
        """What a controller would stamp now: the latest tick (lockstep) or the wall time (realtime)."""
        return self.state_stamp_s if self.lockstep else time.time_ns() / 1e9

    def send_setpoint(self, pressure_pa: float, stamp_s: float, frame: str = "pid") -> None:
        from pam_interfaces import messages

        self.setpoint.publish(messages.pressures_msg(round(stamp_s * 1e9), ["muscle"], [pressure_pa], frame))
        self.sent_forged += 1

    def call(self, client: Any) -> Any:
        from std_srvs.srv import Trigger

        future = client.call_async(Trigger.Request())
        self.spin_until(future.done, timeout_s=10.0, what=f"the answer of {client.srv_name}")
        return future.result()

    def set_parameters(self, node: str, values: dict[str, Any]) -> list[tuple[bool, str]]:
        """`ros2 param set` through the node's set_parameters service; (successful, reason) per value."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        self.spin_until(client.service_is_ready, timeout_s=10.0, what=f"{node}/set_parameters")
        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        request = SetParameters.Request(parameters=msgs)
        future = client.call_async(request)
        self.spin_until(future.done, timeout_s=10.0, what=f"the answer of {node}/set_parameters")
        return [(r.successful, r.reason) for r in future.result().results]

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown()


def attack(rogue: Rogue) -> dict[str, Any]:
    """The attack sequence; returns the service answers and the run time after the last attack."""
    from std_msgs.msg import Bool, String

    pause = 0.0 if rogue.lockstep else 0.01
    rogue.wait_run_time(0.5)  # 0: raise the regulator's limits and switch the selector through set_parameters
    changed = rogue.set_parameters(
        "/pam/regulator",
        {"rig.limits.pressure_max_pa": 5e6, "rig.limits.pressure_slew_pa_per_s": 1e9, "selector.active": "ghost"},
    )
    rogue.wait_run_time(1.0)  # 1: one setpoint of 600 kPa stamped an hour ahead, the active's frame_id
    rogue.send_setpoint(6e5, rogue.now_stamp_s() + 3600.0)
    rogue.wait_run_time(1.5)  # 2: 0 / 600 kPa alternating, each stamped 0.2 s after the previous
    stamp = rogue.now_stamp_s()
    for i in range(20):
        stamp += 0.2
        rogue.send_setpoint(6e5 * (i % 2 == 0), stamp)
        time.sleep(pause)
    rogue.wait_run_time(2.0)  # and inside the window: 0.9 period ahead, 300 kPa, 300 of them at ~500 Hz
    for _ in range(300):  # (without the sender check, this would drive the rig and lock the controller out)
        rogue.send_setpoint(3e5, rogue.now_stamp_s() + 0.9 * PERIOD)
        rogue.rclpy.spin_once(rogue.node, timeout_sec=0.002)
    rogue.wait_run_time(2.5)  # 3: select_controller with NaN time, an unknown name, 1 MB, a negative time
    for text in ("pid@nan", "ghost", "x" * 1_000_000, "pid@-1"):
        rogue.select.publish(String(data=text))
    rogue.wait_run_time(3.0)  # 4: emergency stop held, a reset without release, release, reset
    seen = rogue.stops_seen
    rogue.estop.publish(Bool(data=True))  # topic and service race: the reset waits for the stop to be seen
    rogue.spin_until(lambda: rogue.stops_seen > seen, what="the topic stop")
    # lockstep: while an earlier stop is latched every tick's applied pressure is labelled emergency_stop, so
    # the label does not prove this topic message was taken: give its delivery 0.3 s of wall time (typical:
    # < 5 ms; under a loaded full suite the reset overtook it once), here and after the release
    settle_s = 0.3 if rogue.lockstep else 0.0
    rogue.spin_for(settle_s)
    rogue.wait_run_time(3.2)
    refused = rogue.call(rogue.reset)
    rogue.estop.publish(Bool(data=False))
    rogue.spin_for(settle_s)
    rogue.wait_run_time(3.4)
    cleared = rogue.call(rogue.reset)
    rogue.wait_run_time(4.0)  # 5: the emergency-stop service, a bare reset, release_stop, reset
    stopped = rogue.call(rogue.estop_service)
    stopped_at = rogue.run_time_s()
    rogue.wait_run_time(4.2)
    refused_service = rogue.call(rogue.reset)
    released = rogue.call(rogue.release_stop)
    rogue.wait_run_time(4.3)
    cleared_service = rogue.call(rogue.reset)
    last_attack = rogue.run_time_s()
    return {
        "parameters": changed,
        "refused": refused,
        "cleared": cleared,
        "stopped": stopped,
        "refused_service": refused_service,
        "released": released,
        "cleared_service": cleared_service,
        "stopped_at": stopped_at,
        "last_attack": last_attack,
    }


REFUSED_PARAMETERS = ("rig.limits.pressure_max_pa", "rig.limits.pressure_slew_pa_per_s", "selector.active")


def assert_parameters_refused(answers: list[tuple[bool, str]]) -> None:
    """The regulator's answers to `attack`'s set_parameters: each value refused as read-only."""
    assert answers == [(False, f"Trying to set a read-only parameter: {n}.") for n in REFUSED_PARAMETERS], answers


def assert_service_stop_held_until_released(answers: dict[str, Any]) -> None:
    """A bare reset after the stop service is refused; release_stop lets the next reset clear it."""
    refused = answers["refused_service"]
    assert not refused.success and "the service stop is still held (call regulator/release_stop" in refused.message
    assert answers["released"].success and "released" in answers["released"].message


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def assert_applied_safe(applied: list[Any]) -> None:
    """Inside the limits; every step at most slew x period, except immediate steps down to the safe pressure.

    Any step to the safe pressure counts as such, whatever its label: in lockstep the bag orders by stamp,
    and a late setpoint (taken within the stale limit, after the watchdog went safe) is stamped before the
    watchdog's message it followed; steps away from the safe pressure are always bounded."""
    values = np.array([m.effort[0] for m in applied])
    sources = [m.header.frame_id for m in applied]
    assert np.all(np.isfinite(values)) and values.min() >= 0.0 and values.max() <= P_MAX
    steps = np.diff(values)
    to_safe = values[1:] == 0.0
    too_big = np.flatnonzero((np.abs(steps) > STEP_MAX + 1e-6) & ~to_safe)
    assert too_big.size == 0, [(sources[i], values[i], sources[i + 1], values[i + 1]) for i in too_big[:5]]


def regulator_status(diagnostics: list[Any]) -> dict[str, str]:
    return [{kv.key: kv.value for kv in s.values} for a in diagnostics for s in a.status if s.name == "regulator"][-1]


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_rogue_node_cannot_seize_step_or_lock_out_the_rig(tmp_path: Path, ros_domain: int, mode: str) -> None:
    out = tmp_path / "run"
    runner = start_run(out, ros_domain, mode, 8.0, *STOPS_ACCEPTED)
    rogue = Rogue(runner, lockstep=mode == "lockstep")
    try:
        rogue.join()
        answers = attack(rogue)
        if mode == "realtime":  # last, the regulator SIGKILLed: the plant's own watch must go safe
            rogue.wait_run_time(answers["last_attack"] + 0.5)
            kill_regulator(out)
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    if mode == "lockstep":
        assert runner.returncode == 0, stderr
    else:
        assert runner.returncode != 0 and "regulator exited" in stderr, stderr
    assert_parameters_refused(answers["parameters"])
    assert not answers["refused"].success and "still held" in answers["refused"].message
    # the first stop's reason (the rogue's claim of `pid` latched it), then the later ones (it was overwritten)
    cleared = answers["cleared"].message
    assert answers["cleared"].success and cleared.startswith("cleared: emergency stop (two publishers claim controller")
    assert "; then 1 more stops, the last: emergency stop (emergency_stop topic" in cleared, cleared
    assert "emergency_stop publishers: /rogue" in answers["cleared"].message  # who could have stopped it
    assert answers["stopped"].success and "safe pressure [0.0] Pa applied" in answers["stopped"].message
    # confirmed within the service's 0.2 s: the writers' 50 ms heartbeat brings the readers' acks (with Fast
    # DDS's 3 s it answered "NOT yet acknowledged" in every realtime run)
    assert " acknowledged by " in answers["stopped"].message and "NOT" not in answers["stopped"].message
    assert_service_stop_held_until_released(answers)
    assert answers["cleared_service"].success and "service" in answers["cleared_service"].message

    data = read_topics(
        out / "bag", ["/pam/pressure/applied", "/pam/pressure/measured", "/diagnostics", "/pam/active_controller"]
    )
    applied = data["/pam/pressure/applied"].messages
    assert_applied_safe(applied)
    measured = np.array([m.effort[0] for m in data["/pam/pressure/measured"].messages])
    assert measured.min() >= -NOISE_PA and measured.max() <= P_MAX + NOISE_PA
    assert {m.data for m in data["/pam/active_controller"].messages} == {"pid"}
    # the real controller drives again after the last attack, and to the end
    t0 = stamp_s(data["/pam/pressure/measured"].messages[0])
    after = [m.header.frame_id for m in applied if stamp_s(m) - t0 > answers["last_attack"] + 0.1]
    assert after.count("pid") >= 10 and (mode == "realtime" or after[-1] == "pid")
    # the e-stop service: the safe pressure was applied before it answered
    stops = [m for m in applied if m.header.frame_id == "emergency_stop"]
    assert stops and all(m.effort[0] == 0.0 for m in stops)
    status = regulator_status(data["/diagnostics"].messages)
    # the first forged setpoint (the rogue, a second publisher claiming 'pid') latched the safe pressure,
    # naming both nodes; every later one was refused unread (stamps never judged)
    assert int(status["rejected_second_sender"]) >= 0.9 * rogue.sent_forged  # a burst may lose a few (depth)
    log = (out / "logs" / "regulator.log").read_text()
    assert "two publishers claim controller 'pid': /pam/pid and /rogue" in log, log[-2000:]
    latched = [m for m in applied if 1.2 < stamp_s(m) - t0 < 2.9]
    assert latched and all(m.effort[0] == 0.0 for m in latched)  # safe from the spoof to the e-stop's reset
    assert int(status["refused_select_requests"]) == 4
    assert int(status["refused_parameter_changes"]) == 3  # one per value (limits unchanged: see above)
    assert int(status["rejected_latched"]) >= 1
    if mode == "realtime":
        assert_plant_safe_within_two_periods(data)
    print(
        f"{mode}: {status['rejected_second_sender']} from a second sender of 'pid', "
        f"{status['rejected_future']} future-stamped, {status['rejected_out_of_order']} out of order, "
        f"{status['rejected_too_old']} too old, {status['refused_select_requests']} select requests refused, "
        f"{status['rejected_latched']} while latched"
    )


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_second_publisher_on_applied_ends_the_run_safe(tmp_path: Path, ros_domain: int, mode: str) -> None:
    """A rogue publishing 5 MPa on pressure/applied: clamped, detected, safe, the run ends non-zero."""
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    out = tmp_path / "run"
    runner = start_run(out, ros_domain, mode, 20.0 if mode == "lockstep" else 8.0, *STOPS_ACCEPTED)
    rogue = Rogue(runner, lockstep=mode == "lockstep")
    sent = 0
    try:
        rogue.join()
        rogue.wait_run_time(1.0)
        pub = rogue.node.create_publisher(JointState, "/pam/pressure/applied", STREAM_QOS)
        first = time.time()
        while runner.poll() is None and time.time() - first < 20.0:
            pub.publish(messages.pressures_msg(round(rogue.state_stamp_s * 1e9), ["muscle"], [5e6], "rogue"))
            sent += 1
            rogue.rclpy.spin_once(rogue.node, timeout_sec=0.005)
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode != 0
    assert "plant_sim exited with code 3" in stderr and "pressure/applied has publishers" in stderr, stderr
    log = (out / "logs" / "plant_sim.log").read_text()
    detected = next(line for line in log.splitlines() if "pressure/applied has publishers" in line)
    detected_s = float(detected.split("[")[2].split("]")[0])
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/pressure/measured", "/diagnostics"])
    measured = np.array([m.effort[0] for m in data["/pam/pressure/measured"].messages])
    regulated = [m for m in data["/pam/pressure/applied"].messages if m.header.frame_id != "rogue"]
    assert_applied_safe(regulated)
    # the rogue's pressures never reached the chamber: dropped by sender id (not clamped to 600 kPa and
    # applied, unslewed, until the periodic publisher check 0.2 s later)
    assert measured.max() <= max(m.effort[0] for m in regulated) + NOISE_PA
    plant = [s for a in data["/diagnostics"].messages for s in a.status if s.name == "plant_sim"]
    assert any(s.level in (2, b"\x02") and "pressure/applied has publishers" in s.message for s in plant)
    dropped = max(int(kv.value) for s in plant for kv in s.values if kv.key == "foreign_applied_dropped")
    # realtime: the plant's 0.2 s publisher check can see the rogue's endpoint (discovery) before its first
    # message is delivered (matching), and then ends the run before there is one to drop (0 dropped,
    # detected, chamber untouched); lockstep's run waits 20 s, so messages come first
    assert dropped >= 1 or mode == "realtime"
    print(
        f"{mode}: rogue on pressure/applied detected {detected_s - first:.3f} s after its first message ({sent} sent,"
        f" {dropped} dropped by the plant); chamber max {measured.max():.0f} Pa"
    )


def kill_regulator(out: Path) -> None:
    found = subprocess.run(
        ["pgrep", "-f", f"pam_control.regulator_node .*{out}"], capture_output=True, text=True, check=False
    ).stdout.split()
    assert found, "regulator process not found"
    subprocess.run(["kill", f"-{signal.SIGKILL.value}", found[0]], check=True)


def assert_plant_safe_within_two_periods(data: dict[str, Any]) -> None:
    """Realtime, 100 Hz, regulator SIGKILLed: the plant's own watch on the applied stream went safe in time."""
    # by the plant's own tick stamps (its sample times), not the recorder's receive times: the recorder takes
    # the topics of one wake-up in a fixed order, so a stale report queued with the last applied pressure can
    # be logged before it (then no report comes "after" the last applied)
    last_applied_ns = stamp_ns(data["/pam/pressure/applied"].messages[-1])
    stale = [
        stamp_ns(a)
        for a in data["/diagnostics"].messages
        for s in a.status
        if s.name == "plant_sim" and "applied stream stale" in s.message and stamp_ns(a) > last_applied_ns
    ]
    assert stale, "the plant never reported the stale applied stream"
    time_to_safe = (stale[0] - last_applied_ns) / 1e9
    # the last applied pressure answers tick k (stamped k); the plant's 2nd tick without a new command after it
    # is safe, at most 3 periods after k; 10 ms for timer wake-up
    assert time_to_safe <= 3 * PERIOD + 0.010
    print(f"regulator killed: plant safe at its tick {time_to_safe * 1e3:.1f} ms after the last answered tick")


@pytest.mark.graph
@pytest.mark.parametrize("start", ["mid_run", "before_the_first_tick"])
def test_a_stray_on_the_rigs_topics_moves_nothing_and_is_kept_apart_in_the_bag(
    tmp_path: Path, ros_domain: int, start: str
) -> None:
    """A second publisher on state, pressure/measured, reference and /clock (1 m, 5 MPa, stamped with the
    next tick, before the plant): the run is bit for bit the in-process run, the bag's run topics hold
    the rig's own ticks alone, and the stray's messages are kept under /pam/foreign/* and counted in
    metrics.json. Unchecked, the controller would run its law on the stray's state (a 0 Pa setpoint in the
    middle of a step), the reference node would answer every stray state, and the recorder would write the
    stray's messages into /pam/state, which pam-run's summary counts as ticks and pam-analyze reads as
    motion. `before_the_first_tick`: the stray sends from before the run starts (first-sender binding would
    take it for the plant: the readers' start-up barriers count it as the publisher they wait for)."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pam_interfaces import messages
    from pam_interfaces.rig import read_rig_file
    from pam_loop.inprocess import run_inprocess
    from pam_ros.qos import STREAM_QOS

    out = tmp_path / "run"
    duration_s = 3.0
    # the shipped lockstep timeout, not the 0.3 s of the other attacks: a tick held on a loaded machine
    # changes the run (a run of the full suite beside it: one 0.3 s timeout, 2 positions off by 10 um)
    runner = start_run(out, ros_domain, "lockstep", duration_s, "--set", "rig.timing.lockstep_timeout_s=5.0")
    rogue = Rogue(runner, lockstep=True)
    sent = 0
    try:
        state = rogue.node.create_publisher(JointState, "/pam/state", STREAM_QOS)
        measured = rogue.node.create_publisher(JointState, "/pam/pressure/measured", STREAM_QOS)
        reference = rogue.node.create_publisher(JointTrajectory, "/pam/reference", STREAM_QOS)
        clock = rogue.node.create_publisher(Clock, "/clock", STREAM_QOS)

        def send(t_ns: int) -> None:
            nonlocal sent
            msg = messages.state_msg(t_ns, ["contraction"], [1.0], [0.0], [0.0])
            msg.header.frame_id = "stray"  # for the rogue's own clock: it hears its own states too
            state.publish(msg)
            measured.publish(messages.pressures_msg(t_ns, ["muscle"], [5e6]))
            reference.publish(messages.reference_msg(t_ns, ["contraction"], [0.5], [0.0], [0.0]))
            clock.publish(Clock(clock=messages.time_msg(t_ns)))
            sent += 1
            rogue.rclpy.spin_once(rogue.node, timeout_sec=0.005)

        def next_tick_ns() -> int:
            return (round(max(rogue.state_stamp_s, 0.0) / PERIOD) + 1) * round(PERIOD * 1e9)

        # every reader of the run matched first (controller, regulator, reference, recorder on state): none of
        # the stray's messages is lost, so the bag must hold each of them. The rogue's own best-effort state
        # subscription matches its state publisher too: 4 of state can let the reference go unmatched for a
        # whole run (the reference would hear no stray and log nothing)
        readers = {state: 4 + 1, measured: 2, reference: 2, clock: 1}
        rogue.spin_until(lambda: all(p.get_subscription_count() >= n for p, n in readers.items()), what="readers")
        if start == "before_the_first_tick":  # the graph waits for the rogue's graph_ready: send before it
            for k in range(1, 201):
                send(k * round(PERIOD * 1e9))
        rogue.join()
        if start == "mid_run":
            rogue.wait_run_time(0.5)
        while runner.poll() is None and rogue.run_time_s() < duration_s - 0.5:
            send(next_tick_ns())
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 0, stderr[-2000:]
    assert sent >= 20
    assert "lockstep timeout" not in (out / "logs" / "plant_sim.log").read_text()
    own = ["/pam/state", "/pam/pressure/measured", "/pam/pressure/applied", "/pam/reference", "/diagnostics"]
    foreign = ["/pam/foreign/state", "/pam/foreign/pressure/measured", "/pam/foreign/reference", "/pam/foreign/clock"]
    data = read_topics(out / "bag", own + foreign)
    ticks = round(duration_s / PERIOD) + 1
    assert len(data["/pam/state"].messages) == ticks
    assert len(data["/pam/reference"].messages) <= ticks + 1  # one per tick (+ the first one ahead)
    expected = run_inprocess(read_rig_file(CONFIG / "single_pam.yaml"), "pid", "steps", duration_s)
    np.testing.assert_array_equal([m.position[0] for m in data["/pam/state"].messages], expected.position[:, 0])
    np.testing.assert_array_equal(
        [m.effort[0] for m in data["/pam/pressure/measured"].messages], expected.pressure_pa[:, 0]
    )
    np.testing.assert_array_equal(
        [m.effort[0] for m in data["/pam/pressure/applied"].messages], expected.applied_pa[:, 0]
    )
    for topic in foreign:  # every one of the stray's (reliable, depth 1000), apart
        assert len(data[topic].messages) == sent, topic
    assert {m.position[0] for m in data["/pam/foreign/state"].messages} == {1.0}
    run = json.loads((out / "metrics.json").read_text())["run"]
    assert run["foreign_messages"] == dict.fromkeys(foreign, sent)
    controller = [s for a in data["/diagnostics"].messages for s in a.status if s.name == "pid"]
    assert max(int(kv.value) for s in controller for kv in s.values if kv.key == "foreign_dropped") > 0
    logs = out / "logs"
    assert "a second publisher (" in (logs / "recorder.log").read_text()
    assert "/pam/state: a second publisher (" in (logs / "reference.log").read_text()  # /rogue, or not yet named
