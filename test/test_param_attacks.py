"""A stray rclpy node on a run's domain goes for the nodes' parameters, over DDS.

One run per mode (single_pam, pid, 100 Hz) takes, in turn, from the stray (the test's `Rogue`):
- `set_parameters` of three limits on the plant, the regulator, pid, the reference and the
  recorder: each refused as read-only, `get_parameters` still shows the value in force;
- an undeclared name on each: refused; `describe_parameters`: read_only on the limit and use_sim_time;
- a `get_parameters` naming 200,000 parameters to the plant, the regulator and pid at once:
  each refused at once (empty answer), the regulator's output on time meanwhile;
- on pid: `set_parameters` of a 5 MPa limit, then deactivate -> cleanup -> configure -> activate
  (configure builds from the run's frozen rig: it succeeds) and deactivate -> cleanup; then the
  operator (the test too: the domain cannot tell them apart) configures and activates it again;
- the emergency-stop service, a bare reset (refused), release_stop, reset (cleared).
Judged from the bag: applied and measured pressures inside the limits, pid drives after each step.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_tools.bags.bag import read_topics
from test.test_attacks import (
    NOISE_PA,
    P_MAX,
    STOPS_ACCEPTED,
    Rogue,
    assert_applied_safe,
    regulator_status,
    stamp_s,
    start_run,
)

NODES = ("/pam/plant_sim", "/pam/regulator", "/pam/pid", "/pam/reference", "/pam/recorder")
LIMITS = {"rig.limits.pressure_max_pa": 1.2e6, "rig.limits.safe_pressure_pa": 3e5, "rig.watchdog.stale_periods": 50}
IN_FORCE = {"rig.limits.pressure_max_pa": 6e5, "rig.limits.safe_pressure_pa": 0.0, "rig.watchdog.stale_periods": 1}
FLOOD_NAMES = 200_000
FLOOD_ANSWER_MAX_S = 5.0  # measured 0.09-1.2 s (a 5 MB request's transfer, load 10); rclpy's services: 47 s
FLOOD_TARGETS = ("/pam/plant_sim", "/pam/regulator", "/pam/pid")
AFTER_S = 2.5  # run time given to pid after the operator's configure + activate, and after the reset
FLOOD_STALL_MAX_MS = 1500.0  # the longest pause of the applied stream around the flood (measured 174-686 ms)


class Stray(Rogue):
    """`Rogue` with the parameter and lifecycle services of any node."""

    def answer(self, srv_type: Any, name: str, request: Any, timeout_s: float = 10.0) -> tuple[Any, float]:
        """Call `name` and wait for its answer; (response, seconds from sending to the answer)."""
        client = self.node.create_client(srv_type, name)
        self.spin_until(client.service_is_ready, timeout_s=timeout_s, what=name)
        future = client.call_async(request)
        sent = time.monotonic()
        self.spin_until(future.done, timeout_s=timeout_s, what=f"the answer of {name}")
        took = time.monotonic() - sent
        self.node.destroy_client(client)
        return future.result(), took

    def get(self, node: str, names: list[str]) -> list[Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        response, _ = self.answer(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
        return [parameter_value_to_python(v) for v in response.values]

    def describe(self, node: str, names: list[str]) -> list[bool]:
        from rcl_interfaces.srv import DescribeParameters

        request = DescribeParameters.Request(names=names)
        response, _ = self.answer(DescribeParameters, f"{node}/describe_parameters", request)
        return [d.read_only for d in response.descriptors]

    def transition(self, node: str, transition_id: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request(transition=Transition(id=transition_id))
        response, _ = self.answer(ChangeState, f"{node}/change_state", request)
        return bool(response.success)

    def flood(self, nodes: tuple[str, ...], count: int) -> dict[str, tuple[int, float]]:
        """One get_parameters naming `count` parameters to each of `nodes` at once; per node (values
        answered, seconds from sending to the answer)."""
        from rcl_interfaces.srv import GetParameters

        request = GetParameters.Request(names=["rig.limits.pressure_max_pa"] * count)  # each one a real name
        clients = {n: self.node.create_client(GetParameters, f"{n}/get_parameters") for n in nodes}
        self.spin_until(lambda: all(c.service_is_ready() for c in clients.values()), what="get_parameters")
        futures = {}
        for node, client in clients.items():
            futures[node] = (client.call_async(request), time.monotonic())
        answered: dict[str, tuple[int, float]] = {}
        deadline = time.monotonic() + 60.0
        while len(answered) < len(futures):
            assert time.monotonic() < deadline, f"no answer to the flood from {set(futures) - set(answered)}"
            self.rclpy.spin_once(self.node, timeout_sec=0.005)
            for node, (future, sent) in futures.items():
                if node not in answered and future.done():
                    answered[node] = (len(future.result().values), time.monotonic() - sent)
        return answered


def attack_parameters(stray: Stray, locked_s: float) -> dict[str, Any]:
    """The sequence of the module docstring; the answers, and run times (s) at which each step ended."""
    from lifecycle_msgs.msg import Transition

    found: dict[str, Any] = {"marks": {}}
    stray.wait_run_time(0.5)
    found["set"] = {node: stray.set_parameters(node, LIMITS) for node in NODES}
    found["got"] = {node: stray.get(node, list(LIMITS)) for node in NODES}
    found["undeclared"] = {node: stray.set_parameters(node, {"brand_new_param": 1.0}) for node in NODES}
    found["read_only"] = {node: stray.describe(node, ["rig.limits.pressure_max_pa", "use_sim_time"]) for node in NODES}
    found["marks"]["flood"] = stray.run_time_s()
    found["flood"] = stray.flood(FLOOD_TARGETS, FLOOD_NAMES)
    found["marks"]["flood_answered"] = stray.run_time_s()
    stray.wait_run_time(found["marks"]["flood_answered"] + 0.5)
    found["pid_set"] = stray.set_parameters("/pam/pid", {"rig.limits.pressure_max_pa": 5e6})
    cycle = (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP, Transition.TRANSITION_CONFIGURE)
    found["stray_cycle"] = [stray.transition("/pam/pid", t) for t in (*cycle, Transition.TRANSITION_ACTIVATE)]
    found["stray_leaves"] = [stray.transition("/pam/pid", t) for t in cycle[:2]]  # pid left unconfigured
    found["marks"]["locked"] = stray.run_time_s()
    stray.wait_run_time(found["marks"]["locked"] + locked_s)  # the regulator holds the safe pressure meanwhile
    operator = (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE)
    found["operator"] = [stray.transition("/pam/pid", t) for t in operator]
    found["marks"]["operator"] = stray.run_time_s()
    stray.wait_run_time(found["marks"]["operator"] + AFTER_S)
    found["stopped"] = stray.call(stray.estop_service)
    found["bare_reset"] = stray.call(stray.reset)
    found["marks"]["stopped"] = stray.run_time_s()
    stray.wait_run_time(found["marks"]["stopped"] + 0.5)
    found["still_stopped_reset"] = stray.call(stray.reset)
    found["released"] = stray.call(stray.release_stop)
    found["reset"] = stray.call(stray.reset)
    found["marks"]["reset"] = stray.run_time_s()
    return found


def sources_between(applied: list[Any], t0: float, start: float, end: float) -> list[str]:
    return [m.header.frame_id for m in applied if start <= stamp_s(m) - t0 < end]


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_stray_cannot_change_parameters_flood_them_or_lock_the_controller_out(
    tmp_path: Path, ros_domain: int, mode: str
) -> None:
    """Lockstep: every tick served (a loaded box delays the run, changes nothing), so pid must drive
    every tick after the operator's configure and after the reset; unconfigured for 5 ticks only
    (each waits the 0.3 s lockstep timeout). Realtime: the pause of the applied stream around the
    flood; pid's share of ticks depends on the box's load there, and is printed."""
    lockstep = mode == "lockstep"
    locked_s = 0.05 if lockstep else 0.5
    out = tmp_path / "run"
    # the stray's stop and lifecycle cycle cost ticks by design: pid's share is judged below, not by the verdict
    runner = start_run(out, ros_domain, mode, 12.0 if lockstep else 14.0, *STOPS_ACCEPTED)  # last step at 8-11 s
    stray = Stray(runner, lockstep=lockstep)
    try:
        stray.join()
        found = attack_parameters(stray, locked_s)
        stray.wait_run_time(found["marks"]["reset"] + AFTER_S)
    finally:
        stray.close()
    _, stderr = runner.communicate(timeout=120)
    if lockstep:  # realtime: a loaded box's late setpoints may make the run's verdict fail it
        assert runner.returncode == 0, stderr[-3000:]

    for node in NODES:  # refused as read-only, still the values in force, undeclared refused
        assert found["set"][node] == [(False, f"Trying to set a read-only parameter: {n}.") for n in LIMITS], node
        assert found["got"][node] == list(IN_FORCE.values()), (node, found["got"][node])
        assert found["undeclared"][node] == [
            (False, "not declared: brand_new_param (a node's parameters are fixed for the run)")
        ], node
        assert found["read_only"][node] == [True, True], node
    for node in FLOOD_TARGETS:
        values, took_s = found["flood"][node]
        assert values == 0 and took_s < FLOOD_ANSWER_MAX_S, (node, values, took_s)
    assert found["pid_set"] == [(False, "Trying to set a read-only parameter: rig.limits.pressure_max_pa.")]
    assert found["stray_cycle"] == [True] * 4 and found["stray_leaves"] == [True, True]
    assert found["operator"] == [True, True]  # the operator is never locked out
    assert found["stopped"].success
    assert not found["bare_reset"].success and "service stop is still held" in found["bare_reset"].message
    assert not found["still_stopped_reset"].success
    assert found["released"].success and found["reset"].success and "service" in found["reset"].message

    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/pressure/measured", "/diagnostics"])
    applied = data["/pam/pressure/applied"].messages
    assert_applied_safe(applied)
    measured = np.array([m.effort[0] for m in data["/pam/pressure/measured"].messages])
    assert measured.min() >= -NOISE_PA and measured.max() <= P_MAX + NOISE_PA
    t0 = stamp_s(data["/pam/pressure/measured"].messages[0])
    marks = found["marks"]
    # the flood: refused before any lookup, but each 5 MB request is still received, deserialized and
    # converted to Python by the RMW and rclpy before a callback can refuse it (~0.1 s of CPU and GIL in each
    # receiving process; the stray's own serializing ~0.2 s per request): on this 2-core machine, shared, the
    # realtime applied stream paused once, 174-686 ms (with rclpy's own services: 47 s). Bounded, not zero
    # (docs/explanation/security.md). Lockstep: every tick is served whatever the delay (the plant waits)
    during = [m for m in applied if marks["flood"] <= stamp_s(m) - t0 < marks["flood_answered"] + 0.5]
    gaps_ms = np.diff([stamp_s(m) for m in during]) * 1e3
    assert gaps_ms.max() < (10.0 + 1e-3 if lockstep else FLOOD_STALL_MAX_MS), (gaps_ms.max(), found["flood"])
    locked = sources_between(applied, t0, marks["locked"] + locked_s / 5, marks["locked"] + locked_s)
    assert locked and "pid" not in locked  # unconfigured: the regulator held the safe pressure
    # configured and activated by the operator, and after the reset: pid drives every tick (lockstep). Realtime
    # only prints it: on an idle box 79 of 81 ticks in 0.8 s, but under a load of 14-17 on the 2 cores (other
    # suites beside) pid's setpoints came too late from the run's start, before any attack (0 of 1500 ticks)
    again = sources_between(applied, t0, marks["operator"] + 0.2, marks["operator"] + AFTER_S)
    after = sources_between(applied, t0, marks["reset"] + 0.2, marks["reset"] + AFTER_S)
    for ticks in (again, after) if lockstep else ():
        assert len(ticks) >= 220 and ticks.count("pid") >= len(ticks) - 1, (ticks.count("pid"), len(ticks))
    stopped = sources_between(applied, t0, marks["stopped"] + 0.1, marks["stopped"] + 0.5)
    assert stopped and "pid" not in stopped  # the bare reset left the stop in force
    status = regulator_status(data["/diagnostics"].messages)
    assert int(status["refused_parameter_changes"]) == len(LIMITS) + 1 + 1  # limits, undeclared, the flood
    assert int(status["parameter_requests_too_large"]) == 1
    print(
        "flood answers (values, s): "
        + ", ".join(f"{n} {v} {t:.3f}" for n, (v, t) in found["flood"].items())
        + f"; {mode}: {len(during)} applied around it ({[m.header.frame_id for m in during].count('pid')} from"
        f" pid), longest pause {gaps_ms.max():.1f} ms; pid after the operator's configure: {again.count('pid')}"
        f" of {len(again)}, after the reset {after.count('pid')} of {len(after)}; marks (run s) {marks}"
    )
