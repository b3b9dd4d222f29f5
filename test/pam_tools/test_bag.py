"""Bags: a killed recorder is repaired to its last flushed chunk; bags of other writers analyse too."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_interfaces import messages
from pam_tools.bags.bag import read_topics
from pam_tools.bags.runs import load_run, run_metrics
from pam_tools.bags.tools import repair

CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.mark.graph
def test_sigkilled_recorder_loses_at_most_one_second(tmp_path: Path, ros_domain: int) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from pam_ros.qos import STREAM_QOS

    bag = tmp_path / "bag"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.bags.recorder_node",
            "--ros-args",
            "--params-file",
            str(CONFIG / "single_pam.yaml"),
            "-p",
            f"bag.directory:={bag}",
            "-p",
            "graph.roles:=[recorder]",
            "-p",
            "bag.flush_period_s:=0.5",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    rclpy.init()
    node = rclpy.create_node("fake_plant")
    pub = node.create_publisher(JointState, "/pam/state", STREAM_QOS)
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() >= 1, "recorder did not subscribe"
        sent: list[int] = []
        start = time.monotonic()
        while time.monotonic() - start < 3.0:
            stamp = time.time_ns()
            pub.publish(messages.state_msg(stamp, ["x"], np.zeros(1), np.zeros(1), np.zeros(1)))
            sent.append(stamp)
            time.sleep(0.005)
        killed_at = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(10)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    assert not (bag / "metadata.yaml").exists()  # what a SIGKILL leaves: no summary, no metadata
    counts = repair(bag)
    assert counts["/pam/state"] > 0
    stamps = [messages.stamp_ns(m.header.stamp) for m in read_topics(bag, ["/pam/state"])["/pam/state"].messages]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert stamps == sent[: len(stamps)]  # nothing in the middle is missing
    assert killed_at - stamps[-1] < 1_000_000_000  # at most the last second is lost


def test_a_bag_from_rosbags_writer_is_analysed(tmp_path: Path) -> None:
    """A bag written by another writer (rosbags' own, as `ros2 bag record -s mcap` would) loads."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    joint_state = store.types["sensor_msgs/msg/JointState"]
    trajectory = store.types["trajectory_msgs/msg/JointTrajectory"]
    point = store.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    header = store.types["std_msgs/msg/Header"]
    time_type = store.types["builtin_interfaces/msg/Time"]
    duration = store.types["builtin_interfaces/msg/Duration"]
    path = tmp_path / "other"
    t = np.arange(0.0, 2.0, 0.01)
    y = 0.05 * (1.0 - np.exp(-t / 0.3))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        state = writer.add_connection("/pam/state", "sensor_msgs/msg/JointState", typestore=store)
        ref = writer.add_connection("/pam/reference", "trajectory_msgs/msg/JointTrajectory", typestore=store)
        for k, (tk, yk) in enumerate(zip(t, y, strict=True)):
            ns = k * 10_000_000
            stamp = header(stamp=time_type(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")
            msg = joint_state(
                header=stamp, name=["x"], position=np.array([yk]), velocity=np.array([0.0]), effort=np.array([0.0])
            )
            writer.write(state, ns, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            goal = point(
                positions=np.array([0.05]),
                velocities=np.array([0.0]),
                accelerations=np.array([0.0]),
                effort=np.array([], dtype=float),
                time_from_start=duration(sec=0, nanosec=0),
            )
            traj = trajectory(header=stamp, joint_names=["x"], points=[goal])
            writer.write(ref, ns, store.serialize_cdr(traj, "trajectory_msgs/msg/JointTrajectory"))
            del tk
    run = load_run(path)
    metrics = run_metrics(run)
    step = metrics["steps"][0]
    assert step["settling_time_2pct_s"] == pytest.approx(-0.3 * np.log(0.02), abs=0.011)
    assert metrics["tracking"]["max_abs_error"] == pytest.approx(0.05)


@pytest.mark.slow
def test_dataframes_per_topic(tmp_path: Path) -> None:
    """Notebook API: one DataFrame per topic, JointState arrays as named columns."""
    pytest.importorskip("pandas")
    from pam_tools.bags.runs import dataframes

    test_a_bag_from_rosbags_writer_is_analysed(tmp_path)
    frames = dataframes(tmp_path / "other")
    state = frames["/pam/state"]
    assert len(state) == 200
    assert state["position.x"].iloc[-1] == pytest.approx(0.05 * (1 - np.exp(-1.99 / 0.3)))
    assert state.index[1] == pytest.approx(0.01)


def test_info_verifies_the_file_and_repair_never_destroys_its_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """info says truncated/damaged instead of counts; repair writes aside, keeps the input."""
    from pam_tools.bags.tools import info, main, scan
    from test.pam_tools.test_bad_input import small_bag

    def run_main(*argv: str) -> tuple[int, str, str]:
        with pytest.raises(SystemExit) as exit_info:
            main(list(argv))
        captured = capsys.readouterr()
        return exit_info.value.code, captured.out, captured.err

    intact = small_bag(tmp_path / "intact", ticks=300)
    text, verified = info(intact)
    assert verified and "verified: intact_0.mcap complete, CRCs match, 601 messages" in text
    assert "/pam/state: 300" in text
    mcap = intact / "intact_0.mcap"
    whole = mcap.read_bytes()

    truncated = tmp_path / "truncated"
    truncated.mkdir()
    (truncated / "truncated_0.mcap").write_bytes(whole[: len(whole) // 2])
    code, out, _ = run_main("info", str(truncated))
    assert code == 1 and "truncated" in out and "/pam/state:" not in out

    random_bytes = tmp_path / "random"
    random_bytes.mkdir()
    (random_bytes / "random_0.mcap").write_bytes(np.random.default_rng(1).bytes(50_000))
    code, out, _ = run_main("info", str(random_bytes))
    assert code == 1 and "damaged" in out and "InvalidMagic" in out

    flipped = tmp_path / "flipped"
    small_bag(flipped, ticks=300, compression="none")
    data = bytearray((flipped / "flipped_0.mcap").read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside a chunk's messages
    (flipped / "flipped_0.mcap").write_bytes(bytes(data))
    assert scan(flipped / "flipped_0.mcap").status == "damaged"
    code, out, _ = run_main("info", str(flipped))
    assert code == 1 and "damaged" in out and "/pam/state:" not in out

    lying = tmp_path / "lying"
    small_bag(lying, ticks=10)
    meta = lying / "metadata.yaml"
    meta.write_text(meta.read_text().replace("message_count: 10", "message_count: 11", 1))
    code, out, _ = run_main("info", str(lying))
    assert code == 1 and "damaged: metadata.yaml says 11 messages on /pam/state" in out

    # repair of the truncated copy: the input is kept byte for byte, a second repair keeps it too
    cut = (truncated / "truncated_0.mcap").read_bytes()
    code, out, err = run_main("repair", str(truncated))
    assert code == 0, err
    assert (truncated / "truncated_0.mcap.damaged").read_bytes() == cut
    state = read_topics(truncated, ["/pam/state"])["/pam/state"].messages
    assert 0 < len(state) < 300
    assert [m.position[0] for m in state] == pytest.approx([0.001 * k for k in range(len(state))])
    repaired = (truncated / "truncated_0.mcap").read_bytes()
    code, out, _ = run_main("repair", str(truncated))
    assert code == 0 and "repaired: true" in out
    assert (truncated / "truncated_0.mcap").read_bytes() == repaired  # complete: not rewritten
    assert (truncated / "truncated_0.mcap.damaged").read_bytes() == cut
    assert sorted(p.name for p in truncated.iterdir()) == [
        "metadata.yaml",
        "truncated_0.mcap",
        "truncated_0.mcap.damaged",
    ]


def test_repair_of_an_mcap_without_schemas_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.writer import Writer

    from pam_tools.bags.tools import main

    bag = tmp_path / "noschema"
    bag.mkdir()
    path = bag / "noschema_0.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="test")
        channel = writer.register_channel("/pam/state", "cdr", 0)  # schema id 0: no schema
        for k in range(10):
            writer.add_message(channel, k, b"\0\1\0\0" + bytes(12), k)
        writer.finish()
    original = path.read_bytes()
    with pytest.raises(SystemExit) as exit_info:
        main(["repair", str(bag)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1
    assert "/pam/state has no schema" in err[0]
    assert path.read_bytes() == original and sorted(p.name for p in bag.iterdir()) == ["noschema_0.mcap"]
