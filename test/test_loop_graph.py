"""The one-process realtime loop (`pam-run --mode realtime`, `pam_loop`) over DDS, single PAM at 100 Hz.

What a user and a stray see from outside the loop process: every tick in the bag with the numbers of
the in-process loop (the loop's run time is tick x period, so the scheduler changes no number), the
nodes' topics and services, operator commands (select_controller, the emergency stop by topic and by
service, reset) acting on the loop's next tick, a stray's setpoints and lifecycle calls.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess
from pam_tools.bags.bag import read_topics
from test.test_attacks import CONFIG, ROLE, STEP_MAX, STOPS_ACCEPTED, Rogue, stamp_s, start_run

SAFE_PA = 0.0  # single_pam.yaml: rig.limits.safe_pressure_pa


class LoopRogue(Rogue):
    """The rogue of test_attacks on a loop run: the regulator reads no pressure/setpoint (the loop's
    controllers hand theirs over by a direct call), so only the recorder matches that publisher."""

    def join(self) -> None:
        from std_msgs.msg import String

        self.spin_until(
            lambda: (
                self.setpoint.get_subscription_count() >= 1
                and all(p.get_subscription_count() >= 2 for p in (self.select, self.estop))
                and self.reset.service_is_ready()
                and self.estop_service.service_is_ready()
            ),
            what="the rogue's connections",
        )
        self.ready.publish(String(data=ROLE))

    def lifecycle(self, node: str, transition: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        client = self.node.create_client(ChangeState, f"{node}/change_state")
        self.spin_until(client.service_is_ready, timeout_s=10.0, what=f"{node}/change_state")
        future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
        self.spin_until(future.done, timeout_s=10.0, what=f"the answer of {node}/change_state")
        return bool(future.result().success)


def run_loop(out: Path, domain: int, duration_s: float, *extra: str) -> Any:
    import subprocess
    import sys

    cmd = [
        sys.executable, "-m", "pam_tools.run.cli", str(CONFIG / "single_pam.yaml"), "--mode", "realtime",
        "--duration", str(duration_s), "--out", str(out), "--domain-id", str(domain), "--quiet", *extra,
    ]  # fmt: skip
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=180)


@pytest.mark.graph
def test_a_loop_run_records_every_tick_with_the_numbers_of_the_in_process_loop(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    done = run_loop(out, ros_domain, 3.0)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["recorder.log", "rig_loop.log"]  # two processes
    data = read_topics(out / "bag", ["/pam/state", "/pam/pressure/applied", "/pam/pressure/setpoint", "/pam/reference"])
    states, applied = data["/pam/state"].messages, data["/pam/pressure/applied"].messages
    counts = {topic: len(series.messages) for topic, series in data.items()}
    assert set(counts.values()) == {301}, counts
    assert {m.header.frame_id for m in applied} == {"pid"}
    assert [stamp_s(m) for m in states] == [stamp_s(m) for m in applied]  # one stamp per tick, the sample's
    reference = run_inprocess(read_rig_file(CONFIG / "single_pam.yaml"), "pid", "steps", 3.0)
    assert np.array_equal(np.array([m.position for m in states]), reference.position)
    assert np.array_equal(np.array([m.effort for m in applied]), reference.applied_pa)
    control = json.loads((out / "metrics.json").read_text())["control"]
    assert control["controlled_pct"] == 100.0
    gaps = np.diff([stamp_s(m) for m in states])
    assert 0.009 < float(np.median(gaps)) < 0.011  # the wall clock's 100 Hz


@pytest.mark.graph
def test_operator_commands_and_a_stray_over_dds_act_on_the_loops_next_tick(tmp_path: Path, ros_domain: int) -> None:
    """In turn: a stray's setpoints (never applied), select_controller to the standby and back, the
    emergency stop by topic (reset refused while held), by service (answered once written), reset; the
    active controller deactivated over its lifecycle service (the fallback drives, bumplessly), then
    activated and selected again."""
    from std_msgs.msg import Bool, String

    out = tmp_path / "run"
    runner = start_run(
        out,
        ros_domain,
        "realtime",
        7.0,
        "--standby",
        "pid_fallback",
        "--fallback",
        "pid_fallback",
        *STOPS_ACCEPTED,  # the stops and the fallback are the point: the verdict's own tests judge them
        layout="loop",
    )
    rogue = LoopRogue(runner, lockstep=False)
    answers: dict[str, Any] = {}
    try:
        rogue.join()
        rogue.wait_run_time(0.5)
        for _ in range(50):  # the active's name, 600 kPa, stamped now: the loop listens to no setpoint topic
            rogue.send_setpoint(6e5, rogue.now_stamp_s())
            rogue.spin_for(0.002)
        rogue.wait_run_time(1.0)
        rogue.select.publish(String(data="pid_fallback"))
        rogue.wait_run_time(1.5)
        rogue.select.publish(String(data="pid"))
        rogue.wait_run_time(2.0)
        rogue.estop.publish(Bool(data=True))
        rogue.spin_for(0.2)
        answers["refused"] = rogue.call(rogue.reset)
        rogue.estop.publish(Bool(data=False))
        rogue.spin_for(0.2)
        answers["cleared"] = rogue.call(rogue.reset)
        rogue.wait_run_time(3.0)
        answers["stopped"] = rogue.call(rogue.estop_service)
        answers["stopped_at"] = rogue.run_time_s()
        rogue.wait_run_time(3.3)
        answers["refused_service"] = rogue.call(rogue.reset)  # a service stop needs its release first
        answers["released"] = rogue.call(rogue.release_stop)
        rogue.wait_run_time(3.5)
        answers["cleared_service"] = rogue.call(rogue.reset)
        rogue.wait_run_time(4.0)
        answers["deactivated"] = rogue.lifecycle("/pam/pid", 4)  # Transition.TRANSITION_DEACTIVATE
        rogue.wait_run_time(5.0)
        answers["activated"] = rogue.lifecycle("/pam/pid", 3)  # Transition.TRANSITION_ACTIVATE
        rogue.select.publish(String(data="pid"))
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 0, stderr
    assert not answers["refused"].success and "still held" in answers["refused"].message
    assert answers["cleared"].success and "emergency_stop topic" in answers["cleared"].message
    assert answers["stopped"].success and "written to the plant" in answers["stopped"].message
    assert not answers["refused_service"].success and "release_stop" in answers["refused_service"].message
    assert answers["released"].success
    assert answers["cleared_service"].success and "service" in answers["cleared_service"].message
    assert answers["deactivated"] and answers["activated"]
    control = json.loads((out / "metrics.json").read_text())["control"]
    drivers = control["ticks_by_driver"]
    assert control["passed"] and control["min_controlled_pct"] == 0.0
    assert drivers["emergency_stop"] > 0 and drivers["fallback"] > 0 and drivers.get("watchdog", 0) == 0

    applied = read_topics(out / "bag", ["/pam/pressure/applied"])["/pam/pressure/applied"].messages
    t0 = stamp_s(applied[0])
    rows = [(stamp_s(m) - t0, m.header.frame_id, m.effort[0]) for m in applied]
    assert max(p for _, _, p in rows) <= 6e5

    segments = [who for i, (_, who, _) in enumerate(rows) if who != "held" and (i == 0 or rows[i - 1][1] != who)]
    segments = [who for i, who in enumerate(segments) if i == 0 or segments[i - 1] != who]
    # select, select back; topic stop, reset; service stop, release, reset; deactivated, activated + selected
    assert segments == [
        "pid", "pid_fallback", "pid", "emergency_stop", "pid", "emergency_stop", "pid", "pid_fallback", "pid",
    ], segments  # fmt: skip
    stop = [(t, p) for t, who, p in rows if who == "emergency_stop" and t > answers["stopped_at"] - 0.1]
    assert stop and all(p == SAFE_PA for _, p in stop)
    steps = np.abs(np.diff([p for _, _, p in rows]))
    to_safe = np.array([p == SAFE_PA for _, _, p in rows[1:]])
    assert steps[~to_safe].max() <= STEP_MAX + 1e-6  # bumpless: every switch within the slew limit
    time.sleep(0)  # the run is over; nothing left running (communicate returned)


@pytest.mark.graph
def test_the_loops_parameters_are_served_read_only_from_another_process(tmp_path: Path, ros_domain: int) -> None:
    """`ros2 param get/set/describe` reach the loop's nodes by name; the answers come from the parameter
    host (a request of 200,000 names costs that process, not the loop's GIL), refused beyond the bound."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters

    out = tmp_path / "run"
    runner = start_run(out, ros_domain, "realtime", 6.0, layout="loop")
    rogue = LoopRogue(runner, lockstep=False)
    try:
        rogue.join()
        rogue.wait_run_time(0.5)

        def request(node: str, srv: Any, **fields: Any) -> Any:
            client = rogue.node.create_client(
                srv, f"{node}/{srv.__name__.lower().replace('parameters', '_parameters')}"
            )
            rogue.spin_until(client.service_is_ready, timeout_s=20.0, what=f"{client.srv_name}")
            future = client.call_async(srv.Request(**fields))
            rogue.spin_until(future.done, timeout_s=20.0, what=f"the answer of {client.srv_name}")
            return future.result()

        values = {}
        for node in ("/pam/plant_sim", "/pam/regulator", "/pam/reference", "/pam/pid"):
            got = request(node, GetParameters, names=["rig.limits.pressure_max_pa", "rig.timing.control_rate_hz"])
            values[node] = [(v.double_value) for v in got.values]
        described = request("/pam/regulator", DescribeParameters, names=["rig.limits.pressure_max_pa"])
        changed = rogue.set_parameters("/pam/regulator", {"rig.limits.pressure_max_pa": 5e6})
        started = time.monotonic()
        flood = request("/pam/plant_sim", GetParameters, names=[f"n{i}" for i in range(200_000)])
        flood_s = time.monotonic() - started
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 0, stderr
    assert set(map(tuple, values.values())) == {(6e5, 100.0)}
    assert described.descriptors[0].read_only
    assert changed[0][0] is False and "read-only" in changed[0][1]
    assert list(flood.values) == [] and flood_s < 10.0
    log = (out / "logs" / "rig_loop.log").read_text()
    assert "parameters served" in log and "refused get_parameters naming 200000" in log


@pytest.mark.graph
def test_a_second_publisher_on_applied_ends_the_loop_run_safe(tmp_path: Path, ros_domain: int) -> None:
    """A stray's pressure/applied cannot move the loop's plant (it reads no topic), but would stand in the
    record beside the regulator's: the plant's check sees it within 0.2 s and ends the run, outputs safe."""
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    out = tmp_path / "run"
    runner = start_run(out, ros_domain, "realtime", 20.0, layout="loop")
    rogue = LoopRogue(runner, lockstep=False)
    try:
        rogue.join()
        rogue.wait_run_time(0.5)
        pub = rogue.node.create_publisher(JointState, "/pam/pressure/applied", STREAM_QOS)
        started = time.monotonic()
        while runner.poll() is None and time.monotonic() - started < 15.0:
            pub.publish(messages.pressures_msg(time.time_ns(), ["muscle"], [5e6], "rogue"))
            rogue.spin_for(0.01)
        ended_s = time.monotonic() - started
    finally:
        rogue.close()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 1 and "exited with code 3" in stderr, stderr
    assert ended_s < 5.0
    log = (out / "logs" / "rig_loop.log").read_text()
    assert "pressure/applied has publishers" in log
    applied = read_topics(out / "bag", ["/pam/pressure/applied"])["/pam/pressure/applied"].messages
    ours = [m for m in applied if m.header.frame_id != "rogue"]
    assert ours[-1].header.frame_id == "emergency_stop" and ours[-1].effort[0] == SAFE_PA
    assert max(m.effort[0] for m in ours) <= 6e5
