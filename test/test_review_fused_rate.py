"""The fused rig side and the start-up rate check as a stray would see them.

- the fused rig side (`pam-run --fused`) records the same topics and publishes the same
  /diagnostics keys per node as the separate graph (what a bag reader and an operator rely on);
- the start-up rate check's two processes never outlive a SIGKILLed pam-run (no process outlives
  its run), and a second check on the same domain does not feed its echoes into this one.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pam_tools.bags.bag import iter_counts, read_topics

CONFIG = Path(__file__).resolve().parents[1] / "config"


def run_realtime(out: Path, domain: int, *extra: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable, "-m", "pam_tools.run.cli", str(CONFIG / "single_pam.yaml"), "--controller", "pid",
        "--mode", "realtime", "--duration", "1.0", "--out", str(out), "--domain-id", str(domain),
        "--quiet", "--no-rate-check",
        "--min-controlled", "0",  # the topics and keys are judged here; the share on a shared 2-core box is not
        *extra,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def diagnostics_keys(bag: Path) -> dict[str, set[str]]:
    keys: dict[str, set[str]] = {}
    for array in read_topics(bag, ["/diagnostics"])["/diagnostics"].messages:
        for status in array.status:
            keys.setdefault(status.name, set()).update(v.key for v in status.values)
    return keys


@pytest.mark.graph
def test_fused_records_the_topics_and_diagnostics_of_the_separate_graph(tmp_path: Path, ros_domain: int) -> None:
    separate = run_realtime(tmp_path / "separate", ros_domain, "--layout", "nodes")
    fused = run_realtime(tmp_path / "fused", ros_domain, "--fused")
    assert separate.returncode == 0, separate.stderr[-2000:]
    assert fused.returncode == 0, fused.stderr[-2000:]
    topics_separate = {t for t, n in iter_counts(tmp_path / "separate" / "bag") if n}
    topics_fused = {t for t, n in iter_counts(tmp_path / "fused" / "bag") if n}
    assert topics_fused == topics_separate
    keys_separate = diagnostics_keys(tmp_path / "separate" / "bag")
    keys_fused = diagnostics_keys(tmp_path / "fused" / "bag")
    assert set(keys_fused) == set(keys_separate)
    for node, keys in keys_separate.items():
        assert keys_fused[node] >= keys - {k for k in keys if k.startswith("latency_")}, node
    # the fused regulator still sees every tick of the plant: same pacing of its /diagnostics, applied per state
    counts = dict(iter_counts(tmp_path / "fused" / "bag"))
    assert counts["/pam/pressure/applied"] >= 0.9 * counts["/pam/state"], counts


def children_of(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True, check=False).stdout.split()
    return [int(p) for p in found]


def command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] if Path(f"/proc/{pid}").exists() else "X"
    return state != "Z"


@pytest.mark.graph
def test_the_rate_check_pair_dies_with_a_sigkilled_pam_run(tmp_path: Path, ros_domain: int) -> None:
    cmd = [
        sys.executable, "-m", "pam_tools.run.cli", str(CONFIG / "single_pam.yaml"), "--mode", "realtime",
        "--layout", "nodes", "--duration", "1", "--out", str(tmp_path / "run"), "--domain-id", str(ros_domain),
        "--quiet",
    ]  # fmt: skip
    runner = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pair: list[int] = []
    deadline = time.monotonic() + 30.0
    while len(pair) < 2 and time.monotonic() < deadline and runner.poll() is None:
        pair = [p for p in children_of(runner.pid) if "pam_tools.run.rate_check" in command_line(p)]
        time.sleep(0.02)
    assert len(pair) == 2, "the rate check's pair never started"
    runner.send_signal(signal.SIGKILL)
    runner.wait()
    time.sleep(1.0)  # the kernel's parent-death signal is immediate; the pair's own timeout is 20 s
    left = {p: command_line(p) for p in pair if alive(p)}
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"rate check processes outlived pam-run: {left}"


@pytest.mark.graph
def test_two_rate_checks_on_one_domain_do_not_take_each_others_echoes(ros_domain: int) -> None:
    """Two pam-run started together on one domain: each pair on topics of its own (they shared
    /pam_rate_check/out and /back: each pacer took 3 foreign echoes per ping, the pair's CPU +40-50 %)."""
    import threading

    from pam_tools.run.rate_check import PairFigures, measure_pair

    env = dict(os.environ)
    results: list[PairFigures] = []
    threads = [threading.Thread(target=lambda: results.append(measure_pair(200.0, 1.0, env))) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(results) == 2
    for figures in results:
        assert figures.echoed >= 0.5 * figures.sent, figures  # each measured its own loop
        assert figures.unmatched == 0, figures


STOPPED_READER = """
import os, signal, sys, rclpy
from sensor_msgs.msg import JointState
from pam_ros.qos import STREAM_QOS
rclpy.init()
node = rclpy.create_node("paused_reader")
sub = node.create_subscription(JointState, "/pam/pressure/applied", lambda m: None, STREAM_QOS)
while sub.get_publisher_count() < 1:
    rclpy.spin_once(node, timeout_sec=0.05)
for _ in range(20):
    rclpy.spin_once(node, timeout_sec=0.05)
print("matched", flush=True)
os.kill(os.getpid(), signal.SIGSTOP)  # a paused process: its DDS threads acknowledge nothing any more
"""


@pytest.mark.graph
def test_a_flood_or_a_paused_reader_never_holds_the_fused_watchdog_or_plant(tmp_path: Path, ros_domain: int) -> None:
    """One fused run, in turn:

    1. a stray floods setpoints of a foreign name (ignored, counted) as fast as one Python process can
       while the controller is SIGKILLed: the regulator's watchdog (a timer of the data loop, shared
       with the plant's tick in the fused rig side) still applies the safe pressure at once (without
       DRAIN_ROUNDS_MAX the loop would drain the flooded queue without end: safe after 2.4-3.3 s);
    2. a reliable reader of pressure/applied that acknowledges nothing (a paused process, e.g. a node
       in a debugger), then the e-stop service: the plant's next tick (which applies the safe pressure)
       comes within 2 periods (a service waiting up to 0.2 s for every subscriber's ack while holding the
       node lock would hold the fused plant's tick with it: the safe pressure 20 periods late)."""
    from std_srvs.srv import Trigger

    from pam_interfaces import messages
    from test.test_attacks import PERIOD, Rogue, stamp_s, start_run
    from test.test_rig_side import kill_controller

    out = tmp_path / "run"
    runner = start_run(out, ros_domain, "realtime", 5.0, "--fused", "--keep-going", "--no-rate-check")
    reader = subprocess.Popen([sys.executable, "-c", STOPPED_READER], stdout=subprocess.PIPE, text=True)
    rogue = Rogue(runner, lockstep=False)
    sent = 0
    try:
        assert reader.stdout is not None and reader.stdout.readline().strip() == "matched"
        rogue.join()
        rogue.wait_run_time(0.5)
        started = time.monotonic()
        killed = False
        while time.monotonic() - started < 1.5:
            rogue.setpoint.publish(messages.pressures_msg(time.time_ns(), ["muscle"], [5e5], "ghost"))
            sent += 1
            if not killed and time.monotonic() - started > 0.4:
                kill_controller(out)
                killed = True
        flood_s = time.monotonic() - started
        rogue.spin_for(0.3)
        future = rogue.estop_service.call_async(Trigger.Request())
        rogue.spin_until(future.done, timeout_s=10.0, what="the e-stop service's answer")
        answer = future.result()
    finally:
        rogue.close()
        reader.kill()
        reader.wait()
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 1 and "controller pid exited" in stderr, stderr[-2000:]
    assert sent / flood_s > 2000, sent  # a flood, not a trickle
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/pam/state"])
    applied = data["/pam/pressure/applied"].messages
    assert all(m.header.frame_id != "ghost" for m in applied)
    last = max(i for i, m in enumerate(applied) if m.header.frame_id == "pid")
    safe = next(i for i in range(last + 1, len(applied)) if applied[i].header.frame_id == "watchdog")
    assert applied[safe].effort[0] == 0.0
    time_to_safe = stamp_s(applied[safe]) - stamp_s(applied[last])
    assert answer is not None and answer.success and "safe pressure [0.0] Pa applied" in answer.message, answer
    stop = next(m for m in applied if m.header.frame_id == "emergency_stop")
    next_tick = min(t for t in (stamp_s(m) for m in data["/pam/state"].messages) if t > stamp_s(stop))
    print(
        f"flood {sent / flood_s:.0f} setpoints/s: safe {time_to_safe * 1e3:.1f} ms after the last command's sample; "
        f"e-stop answered ({answer.message}), the plant's next tick {1e3 * (next_tick - stamp_s(stop)):.1f} ms after"
    )
    # 2 periods after acceptance + up to 1 period sample-to-acceptance, + margin for a flooded, loaded 2-core box
    assert time_to_safe <= 3 * PERIOD + 0.1, time_to_safe
    assert next_tick - stamp_s(stop) <= 2 * PERIOD + 0.010
