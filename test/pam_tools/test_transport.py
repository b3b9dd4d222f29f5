"""pam-run's `--transport udp` is UDP alone, on the loopback (pam_tools.transport).

Before: pam-run set FASTDDS_BUILTIN_TRANSPORTS=UDPv4 with the discovery range LOCALHOST, for
which rmw_fastrtps sets shared memory + UDP itself and ignores that variable: every data message
went through shared memory, and this machine's /dev/shm held 1.1 GB of killed runs' segments.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pam_interfaces.config import ConfigError
from pam_tools.run_plan import ros_environment
from pam_tools.transport import LOOPBACK_PROFILE, describe, transport_environment

RIG = Path(__file__).resolve().parents[2] / "config" / "single_pam.yaml"

# One node process: publishes Int32 at 500 Hz (`pub`) or counts them (`sub`) for `seconds`, then
# prints its threads' names with their voluntary context switches and the local addresses of its
# UDP sockets (from /proc: its fds' socket inodes in its network namespace's udp table).
NODE = r"""
import json, os, sys, time
import rclpy
from std_msgs.msg import Int32
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("transport_" + role)
got = [0]
if role == "pub":
    pub = node.create_publisher(Int32, "/transport_probe", 10)
    node.create_timer(0.002, lambda: pub.publish(Int32(data=1)))
else:
    node.create_subscription(Int32, "/transport_probe", lambda m: got.__setitem__(0, got[0] + 1), 10)
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
threads = {}
for tid in os.listdir("/proc/self/task"):
    name = open(f"/proc/self/task/{tid}/comm").read().strip()
    switches = next(int(l.split()[1]) for l in open(f"/proc/self/task/{tid}/status") if l.startswith("voluntary"))
    threads[name] = threads.get(name, 0) + switches
inodes = set()
for fd in os.listdir("/proc/self/fd"):
    try:
        link = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        continue
    if link.startswith("socket:["):
        inodes.add(link[8:-1])
addresses = []
for line in open("/proc/self/net/udp").readlines()[1:]:
    fields = line.split()
    if fields[9] in inodes:
        host, port = fields[1].split(":")
        addresses.append(".".join(str(int(host[i : i + 2], 16)) for i in (6, 4, 2, 0)))
print(json.dumps({"received": got[0], "threads": threads, "udp_addresses": sorted(set(addresses))}))
"""


def run_pair(pub_env: dict[str, str], sub_env: dict[str, str], seconds: float = 3.0) -> dict:
    """A publisher and a subscriber process, each with its own environment; the subscriber's figures."""
    pub = subprocess.Popen([sys.executable, "-c", NODE, "pub", str(seconds + 1.0)], env=pub_env, text=True)
    try:
        time.sleep(0.3)
        sub = subprocess.run(
            [sys.executable, "-c", NODE, "sub", str(seconds)],
            env=sub_env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        pub.wait(timeout=60)
    assert sub.returncode == 0, sub.stderr[-2000:]
    return json.loads(sub.stdout.strip().splitlines()[-1])


def shm_switches(figures: dict) -> int:
    return sum(n for name, n in figures["threads"].items() if name.startswith("dds.shm.") and name != "dds.shm.wdog")


def udp_switches(figures: dict) -> int:
    return sum(n for name, n in figures["threads"].items() if name.startswith("dds.udp."))


def test_udp_on_this_host_is_the_loopback_profile_with_the_range_rmw_leaves_alone() -> None:
    env = transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, "udp")
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(LOOPBACK_PROFILE) and LOOPBACK_PROFILE.is_file()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert transport_environment({}, "udp") == env  # LOCALHOST is pam-run's default range
    assert describe(env) == "UDPv4 on the loopback (pam-rigs profile)"
    assert transport_environment(env, "udp") == env  # a run started from a run's environment (benches)
    # wider ranges (two hosts): Fast DDS honours the builtin transports there, no profile
    wide = transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, "udp")
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in wide and wide["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert describe(wide) == "UDPv4 (discovery range SUBNET)"
    shm = transport_environment({}, "shm")
    assert shm["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "FASTDDS_DEFAULT_PROFILES_FILE" not in shm
    assert describe(shm) == "shared memory + UDPv4 (rmw LOCALHOST)"


def test_a_profile_of_the_users_own_is_refused_by_name_not_replaced() -> None:
    with pytest.raises(ConfigError, match=r"FASTDDS_DEFAULT_PROFILES_FILE=/etc/my_dds\.xml is set") as err:
        transport_environment({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}, "udp")
    assert err.value.key == "--transport" and "--transport shm" in str(err.value)
    assert transport_environment({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}, "shm")[
        "FASTDDS_DEFAULT_PROFILES_FILE"
    ] == ("/etc/my_dds.xml")
    with pytest.raises(ConfigError, match="unknown transport 'tcp'"):
        transport_environment({}, "tcp")


@pytest.mark.graph
def test_pam_runs_nodes_talk_udp_on_the_loopback_alone_and_reach_localhost_nodes(
    ros_domain: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Over real processes: the node environment of `pam-run` (default transport) delivers by UDP
    only (no shared-memory receive thread ever wakes), binds its UDP sockets to 127.0.0.1 alone,
    and still exchanges messages with a node started with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    (a test's attacker, a user's tool). `--transport shm` is the positive control: there the data
    goes through shared memory, as it did for `udp` before."""
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    udp = ros_environment(ros_domain, "udp")
    localhost = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

    both = run_pair(udp, udp)
    assert both["received"] > 500  # of ~1500 sent in the window (500 Hz, 3 s; the rest before it matched)
    assert shm_switches(both) == 0 and udp_switches(both) > both["received"] / 2, both["threads"]
    assert both["udp_addresses"] == ["127.0.0.1"], both["udp_addresses"]

    for pub_env, sub_env in ((udp, localhost), (localhost, udp)):
        mixed = run_pair(pub_env, sub_env)
        assert mixed["received"] > 500, mixed
        # one side has no shared memory, so the data came by UDP (a LOCALHOST node's own shared-memory
        # port wakes a few times at start-up: 14-20 here, against one wake per message)
        assert shm_switches(mixed) < mixed["received"] / 20 < udp_switches(mixed), mixed["threads"]

    shm = run_pair(ros_environment(ros_domain, "shm"), ros_environment(ros_domain, "shm"))
    assert shm["received"] > 500 and shm_switches(shm) > shm["received"] / 2, shm["threads"]

    # the loopback profile left in the environment (a user's shell after the README's `ros2 run` lines) with
    # --transport shm and LOCALHOST: rmw's shared memory + UDP still, and the record says so (it said "UDPv4 on
    # the loopback": 1712 shared-memory wakes for 1429 messages, sockets on 0.0.0.0 and the host's address)
    leftover = transport_environment({**localhost, "FASTDDS_DEFAULT_PROFILES_FILE": str(LOOPBACK_PROFILE)}, "shm")
    kept = run_pair(leftover, leftover)
    assert kept["received"] > 500 and shm_switches(kept) > kept["received"] / 2, kept["threads"]
    assert describe(leftover) == "shared memory + UDPv4 (rmw LOCALHOST)"


def test_an_empty_discovery_range_is_pam_runs_localhost_not_rcls_subnet() -> None:
    """`export ROS_AUTOMATIC_DISCOVERY_RANGE=` (empty) was passed on as is: rcl reads empty as SUBNET,
    so both transports went on the network (measured: a node in another network namespace with
    ROS_STATIC_PEERS received 1542 (shm) / 1704 (udp) of a 20 s realtime run's states; 0 with LOCALHOST)."""
    assert transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""}, "shm")["ROS_AUTOMATIC_DISCOVERY_RANGE"] == (
        "LOCALHOST"
    )
    assert transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""}, "udp") == transport_environment({}, "udp")


@pytest.mark.parametrize("reach", ["OFF", "banana", "localhost"])
def test_a_discovery_range_no_run_can_use_is_refused_by_name(reach: str) -> None:
    """OFF: the nodes never find each other (pam-run waited > 150 s without a line); anything else:
    rcl warns in the node logs and takes LOCALHOST, so `--transport udp` ran shared memory + UDP while
    context.json said UDPv4. Now both transports refuse it, one line, exit 2, before anything starts."""
    for transport in ("shm", "udp"):
        with pytest.raises(ConfigError, match=rf"'{reach}' is not a range") as err:
            transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": reach}, transport)
        assert err.value.key == "ROS_AUTOMATIC_DISCOVERY_RANGE"


def test_pam_run_refuses_discovery_range_off_with_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}
    done = subprocess.run(
        [sys.executable, "-m", "pam_tools.run", str(RIG), "--duration", "1", "--quiet", "--out", str(tmp_path / "r")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines() == [
        "pam-run: error: config key 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF' is not a range a run's nodes can "
        "find each other with: one of LOCALHOST, SUBNET, SYSTEM_DEFAULT (OFF: no discovery at all)"
    ]
    assert not (tmp_path / "r").exists()  # nothing started, nothing written
