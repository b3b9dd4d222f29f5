"""Two hosts on one machine: the rig side (plant, regulator, reference, recorder) in one network
namespace, the controller in another, joined by a veth pair with tc netem delay and loss.

Fast DDS runs on UDPv4 only (shared memory would bypass the link: both namespaces share
/dev/shm). Only the namespaces, link and addresses created here are touched, and removed
afterwards. Skipped, with the reason, where the machine forbids namespaces.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess
from pam_tools.bags.bag import read_topics
from pam_tools.bags.runs import load_run

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


@dataclass(frozen=True)
class Hosts:
    rig: str  # namespace names
    control: str
    rig_ip: str
    control_ip: str


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=False)


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    if shutil.which("ip") is None or shutil.which("tc") is None:
        pytest.skip("iproute2 (ip, tc) not installed")
    tag = f"{os.getpid() % 100000}"
    subnet = 10 + os.getpid() % 200
    h = Hosts(f"pamrig{tag}", f"pamctl{tag}", f"10.231.{subnet}.1", f"10.231.{subnet}.2")
    made = _ip("netns", "add", h.rig)
    if made.returncode != 0:
        pytest.skip(f"network namespaces not permitted here: {made.stderr.strip()}")
    try:
        steps = [
            ("netns", "add", h.control),
            ("link", "add", f"v{tag}r", "netns", h.rig, "type", "veth", "peer", "name", f"v{tag}c", "netns", h.control),
        ]
        for ns, dev, addr in ((h.rig, f"v{tag}r", h.rig_ip), (h.control, f"v{tag}c", h.control_ip)):
            steps += [
                ("-n", ns, "addr", "add", f"{addr}/24", "dev", dev),
                ("-n", ns, "link", "set", dev, "up"),
                ("-n", ns, "link", "set", "lo", "up"),
                ("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev),
            ]  # DDS discovery multicast
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"cannot build the two-host network (ip {' '.join(step)}): {done.stderr.strip()}")
        yield h
    finally:
        for ns in (h.rig, h.control):
            _ip("netns", "del", ns)


def impair(hosts: Hosts, netem: tuple[float, float, float], tbf: tuple[str, str, str]) -> str:
    """The same impairment on both ends of the link; which one was applied, for the record.

    netem (delay ms, jitter ms, loss %) where the kernel has it; else tbf (rate, burst,
    latency): a bandwidth-limited link whose queue delays packets and drops what waits
    longer than `latency`. This machine's kernel (Firecracker) has tbf but no netem.
    """
    tag = hosts.rig.removeprefix("pamrig")
    links = ((hosts.rig, f"v{tag}r"), (hosts.control, f"v{tag}c"))
    delay, jitter, loss = netem
    kinds = (
        ["netem", "delay", f"{delay}ms", f"{jitter}ms", "loss", f"{loss}%"],
        ["tbf", "rate", tbf[0], "burst", tbf[1], "latency", tbf[2]],
    )
    errors = []
    for kind in kinds:
        done = [
            subprocess.run(
                ["ip", "netns", "exec", ns, "tc", "qdisc", "replace", "dev", dev, "root", *kind],
                capture_output=True,
                text=True,
                check=False,
            )
            for ns, dev in links
        ]
        if all(d.returncode == 0 for d in done):
            return " ".join(kind)
        errors += [d.stderr.strip() for d in done if d.returncode != 0]
    pytest.skip(f"neither tc netem nor tbf available: {errors}")


def link_drops(hosts: Hosts) -> int:
    """Packets the impaired qdiscs dropped, both ends (tc -s statistics)."""
    total = 0
    for ns in (hosts.rig, hosts.control):
        stats = subprocess.run(
            ["ip", "netns", "exec", ns, "tc", "-s", "qdisc", "show"], capture_output=True, text=True, check=False
        ).stdout
        total += sum(
            int(part.split("dropped")[1].split(",")[0]) for part in stats.split("Sent")[1:] if "dropped" in part
        )
    return total


def run_two_hosts(hosts: Hosts, out: Path, domain: int, *pam_run_args: str) -> subprocess.CompletedProcess:
    """pam-run on the rig host with --external-controllers; pid started on the control host."""
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
        "PYTHONUNBUFFERED": "1",
    }
    rig_cmd = [
        "ip",
        "netns",
        "exec",
        hosts.rig,
        "env",
        f"ROS_STATIC_PEERS={hosts.control_ip}",
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        "--quiet",
        "--external-controllers",
        "--no-rate-check",  # realtime start-up rate check: its own tests (test_rate_check.py)
        # UDP alone, as the controller host's env: shared memory between the namespaces would bypass the link
        "--transport",
        "udp",
        *pam_run_args,
    ]
    runner = subprocess.Popen(rig_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    params = out / "run_params.yaml"
    deadline = time.monotonic() + 30.0
    while not params.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert params.exists(), "pam-run wrote no run parameters"
    sim_time = "true" if "realtime" not in pam_run_args else "false"
    controller_cmd = [
        "ip",
        "netns",
        "exec",
        hosts.control,
        "env",
        f"ROS_STATIC_PEERS={hosts.rig_ip}",
        sys.executable,
        "-m",
        "pam_control.controller_node",
        "--ros-args",
        "-r",
        "__ns:=/pam",
        "--params-file",
        str(CONFIG / "single_pam.yaml"),
        "--params-file",
        str(params),
        "-p",
        f"use_sim_time:={sim_time}",
        "-r",
        "__node:=pid",
        "-p",
        "controller.name:=pid",
    ]
    with (out / "logs" / "pid_control_host.log").open("wb") as log:
        controller = subprocess.Popen(controller_cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        stdout, stderr = runner.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        runner.send_signal(signal.SIGINT)  # a run that never started (no match across the link) is not left running
        try:
            runner.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            runner.kill()
            runner.communicate()
        raise
    finally:
        controller.send_signal(signal.SIGINT)
        try:
            controller.wait(15)
        except subprocess.TimeoutExpired:
            controller.kill()
            controller.wait()
    return subprocess.CompletedProcess(rig_cmd, runner.returncode, stdout, stderr)


@pytest.mark.graph
def test_lockstep_across_a_lossy_link_gives_the_same_run(hosts: Hosts, tmp_path: Path, ros_domain: int) -> None:
    """Delay and loss slow a lockstep run down (reliable QoS resends) but change no number.

    A resend can take longer than the default 2 s lockstep timeout (Fast DDS heartbeats), after
    which the plant would hold the last pressure; on a lossy link the timeout is raised instead."""
    impair(hosts, netem=(1.0, 0.5, 2.0), tbf=("1mbit", "4kb", "5ms"))
    out = tmp_path / "run"
    result = run_two_hosts(hosts, out, ros_domain, "--duration", "2.0", "--set", "rig.timing.lockstep_timeout_s=60")
    assert result.returncode == 0, result.stderr
    run = load_run(out / "bag")
    assert len(run.t_s) == 201
    data = read_topics(out / "bag", ["/pam/pressure/applied", "/diagnostics"])
    applied = data["/pam/pressure/applied"].messages
    assert all(m.header.frame_id == "pid" for m in applied)  # every tick the controller's: no watchdog
    plant = [
        {kv.key: kv.value for kv in s.values}
        for a in data["/diagnostics"].messages
        for s in a.status
        if s.name == "plant_sim"
    ]
    assert plant and plant[-1]["lockstep_timeouts"] == "0"
    local = run_inprocess(read_rig_file(CONFIG / "single_pam.yaml"), "pid", "steps", 2.0)
    assert np.array_equal(run.output, local.position[:, 0])
    assert np.array_equal(run.applied_pa, local.applied_pa)
    drops = link_drops(hosts)
    print(f"lockstep over the impaired link: {drops} packets dropped")  # shown with pytest -s
    assert drops > 0  # the link really lost packets


@pytest.mark.graph
def test_realtime_across_a_bad_link_stays_in_bounds_or_fails_safe(
    hosts: Hosts, tmp_path: Path, ros_domain: int
) -> None:
    """Realtime at 50 Hz over a bad link (netem 5 +- 5 ms, 10 % loss; or tbf 1 Mbit/s, 10 ms queue):
    every applied pressure is the controller's within limits or the watchdog's safe one, and the
    run is recorded."""
    impair(hosts, netem=(5.0, 5.0, 10.0), tbf=("1mbit", "8kb", "10ms"))
    out = tmp_path / "run"
    bad_link = ("--mode", "realtime", "--duration", "4.0", "--set", "rig.timing.control_rate_hz=50.0")
    # the rig's own stale_periods (1, the bound); the watchdog's ticks on a lossy link are the point: any share passes
    result = run_two_hosts(hosts, out, ros_domain, *bad_link, "--min-controlled", "0")
    assert result.returncode == 0, result.stderr
    data = read_topics(out / "bag", ["/pam/state", "/pam/pressure/applied"])
    assert len(data["/pam/state"].messages) >= 150  # 4 s at 50 Hz, recorded
    applied = data["/pam/pressure/applied"].messages
    sources = {m.header.frame_id for m in applied}
    assert sources <= {"pid", "watchdog"} and "pid" in sources
    pressures = np.array([m.effort[0] for m in applied])
    assert np.all(np.isfinite(pressures)) and pressures.min() >= 0.0 and pressures.max() <= 6e5
    watchdog = np.array([m.effort[0] for m in applied if m.header.frame_id == "watchdog"])
    assert np.all(watchdog == 0.0)
    print(
        f"realtime over the impaired link: {len(applied)} applied, {len(watchdog)} by the watchdog, "
        f"{link_drops(hosts)} packets dropped"
    )
