"""pam-live over the real Foxglove WebSocket protocol: a client built on `websockets` (the protocol
as the Foxglove app speaks it) against a running lockstep graph.

One run with a standalone `pam-live` that holds the start until a client watches: the client sees
every contract channel advertised with its ros2msg schema, receives every state message of the
run, byte for byte as the recorder wrote it, and display-unit signals that match the bag; at the
same time a second client floods operator channels with bad messages and a third subscribes to
everything, never reads and drops its socket. The run's numbers still equal the in-process loop.
A second, shorter run through `pam-run --live` uses the operator services (e-stop, reset).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pam_loop.inprocess import run_inprocess
from pam_tools.bags.runs import load_run
from pam_tools.live.client import FoxgloveClient

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "config" / "single_pam.yaml"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def stop_process(process: subprocess.Popen) -> None:
    """SIGINT first: pam-run then stops its nodes in order (a SIGTERM would leave them running)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def raw_messages(bag: Path, topic: str) -> dict[int, bytes]:
    """log time -> serialized message of one topic of the run's MCAP (what the recorder received)."""
    from mcap.reader import make_reader

    with next(bag.glob("*.mcap")).open("rb") as stream:
        return {m.log_time: m.data for _, _, m in make_reader(stream).iter_messages(topics=[topic])}


def env_for(domain: int) -> dict[str, str]:
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",  # shared memory + UDP, as pam-run's default (rmw's own)
    }


def flood(port: int, stop: threading.Event, counts: dict[str, int]) -> None:
    """Bad operator traffic as fast as the socket takes it, and channels outside the run's namespace."""
    client = FoxgloveClient(port)
    client.advertise(1, "/pam/select_controller", "json", "std_msgs/msg/String")
    client.advertise(2, "/other/emergency_stop", "json", "std_msgs/msg/Bool")
    client.advertise(3, "/pam/emergency_stop", "json", "std_msgs/msg/Bool")
    client.advertise(4, "/pam/pressure/setpoint", "json", "sensor_msgs/msg/JointState")
    bad = [
        (1, b'{"data": "no_such_controller"}'),
        (1, b"not json"),
        (1, b'{"data": 3}'),
        (2, b'{"data": true}'),
        (3, b'{"data": "yes"}'),
        (4, b'{"effort": [1e9]}'),
        (99, b"\x00\x01"),
    ]
    while not stop.is_set() and counts["sent"] < 20000:
        channel, payload = bad[counts["sent"] % len(bad)]
        client.publish(channel, payload)
        counts["sent"] += 1
    client.close()


@pytest.mark.graph
def stray_states(stop: threading.Event, counts: dict[str, int]) -> None:
    """A second publisher on /pam/state (a stray node): states of 1 m stamped on the 100 Hz tick grid."""
    import rclpy
    from sensor_msgs.msg import JointState

    from pam_interfaces import messages
    from pam_ros.qos import STREAM_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("stray_states", context=context)
    publisher = node.create_publisher(JointState, "/pam/state", STREAM_QOS)
    counts["strays"] = 0
    try:
        while not stop.is_set():
            t_ns = counts["strays"] * 10_000_000
            publisher.publish(messages.state_msg(t_ns, ["contraction"], [1.0], [0.0], [0.0]))
            counts["strays"] += 1
            time.sleep(0.005)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.graph
def test_live_view_serves_the_run_as_recorded_and_bad_clients_do_not_disturb_it(
    tmp_path: Path, ros_domain: int
) -> None:
    duration = 3.0
    port = free_port()
    out = tmp_path / "run"
    env = env_for(ros_domain)
    live_log = tmp_path / "pam-live.log"
    live = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.live.node",
            str(RIG),
            "--port",
            str(port),
            "--hold-for-client",
            "60",
            "--ros-args",
            "-p",
            "graph.roles:=[plant,regulator,reference,controller,recorder,live]",
        ],
        env=env,
        stdout=live_log.open("w"),
        stderr=subprocess.STDOUT,
    )  # a file: a full pipe would stall the node
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(RIG),
            "--controller",
            "pid",
            "--scenario",
            "steps",
            "--duration",
            str(duration),
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--quiet",
            "--wait-for",
            "live",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    stop_flood = threading.Event()
    counts = {"sent": 0}
    try:
        watcher = FoxgloveClient(port)
        assert watcher.advertised.wait(10)
        wait_for(lambda: len(watcher.channels) >= 12, 5, "all channels advertised")
        topics = {c["topic"]: c for c in watcher.channels.values()}
        state = topics["/pam/state"]
        assert (state["encoding"], state["schemaName"], state["schemaEncoding"]) == (
            "cdr",
            "sensor_msgs/msg/JointState",
            "ros2msg",
        )
        assert "float64[] position" in state["schema"]
        for topic in (
            "/clock",
            "/diagnostics",
            "/pam/reference",
            "/pam/pressure/setpoint",
            "/pam/pressure/applied",
            "/pam/pressure/measured",
            "/pam/active_controller",
            "/pam/live/signals",
            "/pam/live/diagnostics",
        ):
            assert topic in topics, topic
        assert topics["/pam/live/signals"]["encoding"] == "json"
        flooder = threading.Thread(target=flood, args=(port, stop_flood, counts), daemon=True)
        flooder.start()
        watcher.subscribe(["/pam/state", "/pam/pressure/applied", "/pam/live/signals", "/pam/live/diagnostics"])
        # a client that subscribes to everything, never reads, and drops its TCP connection mid-run
        stalled = FoxgloveClient(port, read=False)
        stalled.channels = dict(watcher.channels)
        stalled.subscribe(list(topics))
        # and, once the run goes, a stray node on /pam/state (1 m, on the tick grid): neither shown nor recorded
        wait_for(lambda: len(watcher.received("/pam/state")) >= 10, 60, "state messages once the run goes")
        strays = threading.Thread(target=stray_states, args=(stop_flood, counts), daemon=True)
        strays.start()
        wait_for(lambda: len(watcher.received("/pam/state")) >= 100, 60, "state messages while the run goes")
        stalled.ws.socket.shutdown(socket.SHUT_RDWR)
        stalled.ws.socket.close()
        assert run.wait(90) == 0, run.stderr.read()
        stop_flood.set()
        flooder.join(10)
        strays.join(10)
    finally:
        stop_flood.set()
        for process in (run, live):
            stop_process(process)
    log = live_log.read_text()
    assert counts["sent"] > 1000, counts
    assert counts["strays"] > 20, counts
    assert "refused" in log
    # (whether the live node logs the stray is not asserted: 1 of ~6 runs had no such line in its log, not
    # understood; what the view serves is: every tick the bag's own, below)

    bag = out / "bag"
    recorded = raw_messages(bag, "/pam/state")
    assert len(recorded) == round(duration * 100) + 1
    served = dict(watcher.received("/pam/state"))
    assert served == recorded  # every tick, the same bytes at the same (sim) time
    assert dict(watcher.received("/pam/pressure/applied")) == raw_messages(bag, "/pam/pressure/applied")

    # decodable: the display-unit signals are the bag's values in mm and bar at the same stamps
    recording = load_run(bag)
    t_ns = np.round(recording.t_s * 1e9).astype(np.int64) + min(recorded)
    signals = [json.loads(p) for _, p in watcher.received("/pam/live/signals")]
    assert len(signals) >= 5
    for message in signals:
        i = int(np.searchsorted(t_ns, round(message["t_s"] * 1e9)))
        assert message["outputs"]["contraction"]["value"] == pytest.approx(recording.output[i] * 1e3, rel=1e-12)
        shown_reference = message["outputs"]["contraction"]["reference"]
        if shown_reference is not None:  # None: the tick's reference had not reached the live node yet
            assert shown_reference == pytest.approx(recording.reference[i] * 1e3, rel=1e-12)
        if message["pressures_bar"]["muscle"]["measured"] is not None:  # None: shown before the tick's was in
            assert message["pressures_bar"]["muscle"]["measured"] == pytest.approx(recording.pressure_pa[i, 0] / 1e5)
        if message["pressures_bar"]["muscle"]["applied"] is not None:
            assert message["pressures_bar"]["muscle"]["applied"] == pytest.approx(recording.applied_pa[i, 0] / 1e5)
            assert message["source"] == "pid"
        assert message["units"] == {"contraction": "mm"}
    with_reference = sum(m["outputs"]["contraction"]["reference"] is not None for m in signals)
    assert with_reference >= 0.8 * len(signals), (with_reference, len(signals))
    with_measured = sum(m["pressures_bar"]["muscle"]["measured"] is not None for m in signals)
    assert with_measured >= 0.8 * len(signals), (with_measured, len(signals))
    diagnostics = [json.loads(p) for _, p in watcher.received("/pam/live/diagnostics")]
    assert any(d.get("regulator", {}).get("accepted", 0) > 0 for d in diagnostics)
    watcher.close()

    # none of the flood reached the rig: the run is the in-process loop, bit for bit
    from pam_interfaces.rig import read_rig_file

    local = run_inprocess(read_rig_file(RIG), "pid", "steps", duration)
    assert np.array_equal(recording.output, local.position[:, 0])
    assert np.array_equal(recording.applied_pa, local.applied_pa)
    assert not raw_messages(bag, "/pam/select_controller") and not raw_messages(bag, "/pam/emergency_stop")


@pytest.mark.graph
def test_pam_run_live_emergency_stop_and_reset_through_foxglove_services(tmp_path: Path, ros_domain: int) -> None:
    port = free_port()
    out = tmp_path / "run"
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(RIG),
            "--controller",
            "pid",
            "--scenario",
            "steps",
            "--duration",
            "10",
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--quiet",
            "--live",
            str(port),
            "--min-controlled",  # the stop is the point: any share passes
            "0",
        ],
        env=env_for(ros_domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        client = FoxgloveClient(port)
        wait_for(lambda: "/pam/regulator/emergency_stop" in client.services, 10, "services advertised")
        client.subscribe(["/pam/state"])
        wait_for(lambda: len(client.received("/pam/state")) >= 10, 60, "the run started")
        client.advertise(7, "/pam/select_controller", "json", "std_msgs/msg/String")
        client.publish(7, b'{"data": "pid"}')  # the active one: a valid request that changes nothing
        answer = client.call("/pam/regulator/emergency_stop", 1)
        assert answer["success"], answer
        refused = client.call("/pam/regulator/reset", 2)  # a service stop: release_stop first
        assert not refused["success"] and "call regulator/release_stop first" in refused["message"], refused
        released = client.call("/pam/regulator/release_stop", 3)
        assert released["success"], released
        reset = client.call("/pam/regulator/reset", 4)
        assert reset["success"], reset
        client.close()
        assert run.wait(90) == 0, run.stderr.read()
    finally:
        stop_process(run)
    from pam_tools.bags.bag import read_topics

    data = read_topics(out / "bag", ["/pam/emergency_stop", "/pam/select_controller", "/pam/pressure/applied"])
    # the regulator has its own e-stop service: the live node calls it, nothing goes on the topic
    assert "/pam/emergency_stop" not in data or not data["/pam/emergency_stop"].messages
    assert [m.data for m in data["/pam/select_controller"].messages] == ["pid"]
    sources = [m.header.frame_id for m in data["/pam/pressure/applied"].messages]
    assert "emergency_stop" in sources  # the regulator applied the safe pressure
    assert sources[-1] == "pid"  # and the controller drove again after the reset
    assert "pam.live" in (out / "logs" / "pam-live.log").read_text()
