"""Runs and their data under faults.

A SIGKILLed pam-run leaves no node running and a bag that opens (or is repaired); two pam-run
on one --out: one runs, the other refuses; a disk that fills during a run: one line, the run
stops, `pam-bag repair` on the full disk keeps the original; the recorder's helper node keeps
a name of its own under a launch remap; `pam-replay play` never publishes command topics.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pam_tools.bags.runs import load_run
from pam_tools.bags.tools import info, repair, scan

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "single_pam.yaml"


def start_pam_run(out: Path, domain: int, *extra: str, duration: str = "60") -> subprocess.Popen[str]:
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(RIG),
        "--duration",
        duration,
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        "--quiet",
        "--no-rate-check",  # realtime start-up rate check: its own tests (test_rate_check.py)
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def nodes_of(out: Path) -> list[int]:
    """Pids of live processes started for the run in `out` (their command line names its run_params)."""
    marker = str(out / "run_params.yaml").encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if marker in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def kill_leftovers(out: Path) -> None:
    for pid in nodes_of(out):
        os.kill(pid, signal.SIGKILL)


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_sigkilled_pam_run_leaves_no_node_and_a_readable_bag(tmp_path: Path, ros_domain: int, mode: str) -> None:
    out = tmp_path / "run"
    run = start_pam_run(out, ros_domain, "--mode", mode, "--layout", "nodes")
    try:
        wait_for(lambda: len(nodes_of(out)) == 5, 60.0, "five nodes")
        mcap = out / "bag" / "bag_0.mcap"
        wait_for(lambda: mcap.exists() and mcap.stat().st_size > 0, 60.0, "the recorder")
        plant_log = out / "logs" / "plant_sim.log"
        # in realtime the regulator's watchdog publishes before the plant's first tick: the bag grows
        # before the loop runs, so the loop counts from the plant's "graph ready"
        wait_for(lambda: plant_log.exists() and "graph ready" in plant_log.read_text(), 60.0, "the plant's first tick")
        started_size = mcap.stat().st_size
        wait_for(lambda: mcap.stat().st_size > started_size + 20_000, 60.0, "a running loop")
        children = nodes_of(out)
        run.send_signal(signal.SIGKILL)
        run.wait(10)
        killed = time.monotonic()
        wait_for(lambda: not nodes_of(out), 5.0, "the nodes to end")
        gone_s = time.monotonic() - killed
    finally:
        run.kill()
        kill_leftovers(out)
    # SIGTERM reaches every node at once; their clean close (bag summary, safe outputs) took 1.05-2.19 s
    # here at a load average of 9-13 on 2 cores
    print(f"nodes ended {gone_s:.2f} s after pam-run was SIGKILLed ({mode})")
    assert gone_s < 5.0, f"nodes outlived pam-run by {gone_s:.2f} s"
    assert len(children) == 5
    bag = out / "bag"
    if not (bag / "metadata.yaml").exists():  # SIGTERM closes the bag; a slow close is repaired
        repair(bag)
    text, verified = info(bag)
    assert verified, text
    ticks = len(load_run(bag).t_s)
    assert ticks > 50, ticks


@pytest.mark.graph
def test_two_pam_run_on_one_out_one_writer(tmp_path: Path, ros_domain: int) -> None:
    out = tmp_path / "run"
    runs = [start_pam_run(out, ros_domain, duration="1.0"), start_pam_run(out, ros_domain + 1, duration="1.0")]
    results = []
    try:
        for run in runs:
            _, stderr = run.communicate(timeout=120)
            results.append((run.returncode, stderr))
    finally:
        for run in runs:
            run.kill()
        kill_leftovers(out)
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refusal = next(stderr for code, stderr in results if code == 2).strip().splitlines()
    assert len(refusal) == 1 and "--out" in refusal[0], refusal
    assert "in use by another pam-run" in refusal[0] or "already holds a bag" in refusal[0]
    text, verified = info(out / "bag")
    assert verified, text
    assert len(load_run(out / "bag").t_s) == 101  # 1 s at 100 Hz, ticks 0..100: the first run's bag, whole


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 200 kB tmpfs (a disk that fills during a run); skipped where mounting is not permitted."""
    mount = tmp_path / "disk"
    mount.mkdir()
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mount)], capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.graph
def test_disk_full_during_a_run_and_repair_on_the_full_disk(small_disk: Path, tmp_path: Path, ros_domain: int) -> None:
    out = small_disk / "run"
    run = start_pam_run(out, ros_domain)
    try:
        _, stderr = run.communicate(timeout=120)
    finally:
        run.kill()
        kill_leftovers(out)
    lines = stderr.strip().splitlines()
    assert run.returncode == 1, stderr
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert "recorder" in lines[0] and "No space left on device" in lines[0] and "pam-bag repair" in lines[0]
    assert (out / "context.json").exists() and (out / "run_params.yaml").exists()  # the run's metadata
    bag = out / "bag"
    mcap = bag / "bag_0.mcap"
    original = mcap.read_bytes()
    assert scan(mcap).status == "truncated"
    result = subprocess.run(
        [sys.executable, "-m", "pam_tools.bags.tools", "repair", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 1, result.stderr
    assert "No space left on device" in result.stderr and "untouched" in result.stderr
    assert mcap.read_bytes() == original  # the only copy is kept as it was
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap"]  # nothing half-written beside it
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)
    counts = repair(copy)
    assert (copy / "bag_0.mcap.damaged").read_bytes() == original
    assert sum(counts.values()) == sum(scan(mcap).counts.values()) > 1000
    assert info(copy)[1]


@pytest.mark.graph
def test_recorder_helper_node_keeps_its_own_name_under_a_launch_remap(tmp_path: Path, ros_domain: int) -> None:
    """`ros2 launch` with name="recorder" passes `-r __node:=recorder`: node names stay unique."""
    import rclpy

    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.bags.recorder_node",
            "--ros-args",
            "-r",
            "__ns:=/pam",
            "-r",
            "__node:=recorder",
            "--params-file",
            str(RIG),
            "-p",
            f"bag.directory:={tmp_path / 'bag'}",
            "-p",
            "graph.roles:=[recorder]",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rclpy.init()
    node = rclpy.create_node("name_probe")
    try:

        def ours() -> list[tuple[str, str]]:
            return sorted(n for n in node.get_node_names_and_namespaces() if n[0] != "name_probe")

        wait_for(lambda: len(ours()) >= 2, 30.0, "the recorder's nodes")
        time.sleep(0.5)
        names = ours()
    finally:
        node.destroy_node()
        rclpy.shutdown()
        recorder.send_signal(signal.SIGINT)
        recorder.wait(30)
    assert names == [("recorder", "/pam"), ("recorder_io", "/pam")]


@pytest.mark.graph
def test_replay_never_publishes_command_topics_by_default(tmp_path: Path, ros_domain: int) -> None:
    """A whole bag played into a live graph: the state arrives, the pressure commands do not."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    from pam_ros.qos import STREAM_QOS
    from test.pam_tools.test_bad_input import small_bag

    bag = small_bag(tmp_path / "bag", ticks=50)
    rclpy.init()
    node = rclpy.create_node("live_rig_probe")
    received: dict[str, int] = {"state": 0, "applied": 0, "emergency_stop": 0, "remapped": 0}

    def count(key: str):
        def callback(_msg: object) -> None:
            received[key] += 1

        return callback

    node.create_subscription(JointState, "/pam/state", count("state"), STREAM_QOS)
    node.create_subscription(JointState, "/pam/pressure/applied", count("applied"), STREAM_QOS)
    node.create_subscription(Bool, "/pam/emergency_stop", count("emergency_stop"), STREAM_QOS)
    node.create_subscription(JointState, "/replay/pam/pressure/applied", count("remapped"), STREAM_QOS)
    other_rig = rclpy.create_node("plant_sim", namespace="/sim")  # a live rig in another namespace
    other_rig.create_subscription(JointState, "/sim/pressure/applied", count("other_rig"), STREAM_QOS)
    received["other_rig"] = 0
    try:
        for args in (
            [],
            ["--topics", "/pam/pressure/applied", "--remap", "/pam/pressure/applied:=/replay/pam/pressure/applied"],
        ):
            play = subprocess.Popen(
                [sys.executable, "-m", "pam_tools.bags.replay", "play", str(bag), "--rate", "20", *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            while play.poll() is None:
                rclpy.spin_once(node, timeout_sec=0.05)
            stderr = play.stderr.read()
            assert play.returncode == 0, stderr
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
            if not args:
                assert "not publishing the command topics /pam/emergency_stop, /pam/pressure/applied" in stderr
        refused = subprocess.run(
            [
                sys.executable,
                "-m",
                "pam_tools.bags.replay",
                "play",
                str(bag),
                "--topics",
                "/pam/pressure/applied",
                "--remap",
                "/pam/pressure/applied:=/sim/pressure/applied",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert refused.returncode == 2, refused.stderr
        assert refused.stderr.strip().splitlines() == [
            "pam-replay: error: /sim/pressure/applied: a live plant_sim (/sim) subscribes to it; a replayed "
            "command must not reach a rig"
        ]
        # a live rig whose nodes were renamed: known by its plant's state topic, not by node names
        renamed = rclpy.create_node("left_valve", namespace="/sim2")
        renamed.create_subscription(JointState, "/sim2/pressure/applied", count("renamed_rig"), STREAM_QOS)
        renamed.create_publisher(JointState, "/sim2/state", STREAM_QOS)
        received["renamed_rig"] = 0
        refused = subprocess.run(
            [
                sys.executable,
                "-m",
                "pam_tools.bags.replay",
                "play",
                str(bag),
                "--topics",
                "/pam/pressure/applied",
                "--remap",
                "/pam/pressure/applied:=/sim2/pressure/applied",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        renamed.destroy_node()
        assert refused.returncode == 2, refused.stderr
        assert refused.stderr.strip().splitlines() == [
            "pam-replay: error: /sim2/pressure/applied: a live rig publishes /sim2/state; a replayed command must "
            "not reach a rig"
        ]
        # a live rig in the bag's own namespace: its plant publishes state, so nothing is replayed into it
        live_plant = rclpy.create_node("plant_sim", namespace="/pam")
        live_plant.create_publisher(JointState, "/pam/state", STREAM_QOS)
        refused = subprocess.run(
            [sys.executable, "-m", "pam_tools.bags.replay", "play", str(bag), "--rate", "20"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        live_plant.destroy_node()
        assert refused.returncode == 2, refused.stderr
        last = refused.stderr.strip().splitlines()[-1]  # the node's name may not be discovered yet: "a node"
        assert last.startswith("pam-replay: error: /pam/state: ") and last.endswith(
            "publishes it live; replayed messages would mix with the live graph's (remap the bag out of it, "
            "e.g. --remap /pam/state:=/replay/pam/state)"
        ), last
    finally:
        other_rig.destroy_node()
        node.destroy_node()
        rclpy.shutdown()
    assert received == {
        "state": 50,
        "applied": 0,
        "emergency_stop": 0,
        "remapped": 50,
        "other_rig": 0,
        "renamed_rig": 0,
    }
