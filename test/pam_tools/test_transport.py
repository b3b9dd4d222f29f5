"""pam-run's `--transport udp` is UDP alone, on the loopback (pam_tools.run.transport).

Before: pam-run set FASTDDS_BUILTIN_TRANSPORTS=UDPv4 with the discovery range LOCALHOST, for
which rmw_fastrtps sets shared memory + UDP itself and ignores that variable: every data message
went through shared memory, and this machine's /dev/shm held 1.1 GB of killed runs' segments.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

from pam_interfaces.config import ConfigError
from pam_tools.run.plan import ros_environment
from pam_tools.run.transport import (
    LOOPBACK_PROFILE,
    WRITERS_PROFILE,
    auto_note,
    choose,
    describe,
    socket_buffer_warning,
    transport_environment,
)

RIG = Path(__file__).resolve().parents[2] / "config" / "single_pam.yaml"

# One node process: publishes Int32 at 500 Hz until SIGINT (`pub`), or counts them (`sub`) for
# `seconds` from the first one (start-up and discovery take seconds more on a loaded machine: a
# fixed window from the start can count 0 of them there), then prints its threads' names
# with their voluntary context switches and the local addresses of its UDP sockets (from /proc:
# its fds' socket inodes in its network namespace's udp table).
NODE = r"""
import json, os, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Int32
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("transport_" + role)
if role == "pub":
    pub = node.create_publisher(Int32, "/transport_probe", 10)
    node.create_timer(0.002, lambda: pub.publish(Int32(data=1)))
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    sys.exit(0)
got = [0]
node.create_subscription(Int32, "/transport_probe", lambda m: got.__setitem__(0, got[0] + 1), 10)
first = None
deadline = time.monotonic() + 30.0  # for the first message
while time.monotonic() < (deadline if first is None else first + seconds):
    rclpy.spin_once(node, timeout_sec=0.05)
    if first is None and got[0]:
        first = time.monotonic()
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
    pub = subprocess.Popen([sys.executable, "-c", NODE, "pub", "0"], env=pub_env, text=True)
    try:
        sub = subprocess.run(
            [sys.executable, "-c", NODE, "sub", str(seconds)],
            env=sub_env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        pub.send_signal(signal.SIGINT)  # not SIGKILL: a killed shared-memory node leaves its segments
        try:
            pub.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pub.kill()
            pub.wait()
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
    # only the writers' heartbeat profile there, as with shm
    assert wide["FASTDDS_DEFAULT_PROFILES_FILE"] == str(WRITERS_PROFILE)
    assert wide["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert describe(wide) == "UDPv4 (discovery range SUBNET)"
    shm = transport_environment({}, "shm")
    assert shm["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert shm["FASTDDS_DEFAULT_PROFILES_FILE"] == str(WRITERS_PROFILE) and WRITERS_PROFILE.is_file()
    assert describe(shm) == "shared memory + UDPv4 (rmw LOCALHOST)"
    # a run's environment handed to another run (benches, a shell after the how-to's `ros2 run` lines): the other
    # transport's profile, not the first's, and the range LOCALHOST (the SUBNET is the loopback profile's: kept
    # without it, Fast DDS's default transports would go on the network, multicast discovery on every interface)
    assert transport_environment(env, "shm") == shm
    assert transport_environment(shm, "udp") == env


def test_a_missing_or_malformed_profile_of_ours_is_refused_by_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fast DDS runs with its defaults when the profile file is missing or malformed (an XMLPARSER line in
    each node's log): no heartbeat profile, and for udp UDP on every interface. Refused by name instead."""
    from pam_tools.run import transport

    missing, broken = tmp_path / "fastdds_writers.xml", tmp_path / "fastdds_udp_loopback.xml"
    broken.write_text("<dds><profiles>")
    monkeypatch.setattr(transport, "WRITERS_PROFILE", missing)
    monkeypatch.setattr(transport, "LOOPBACK_PROFILE", broken)
    with pytest.raises(ConfigError, match=r"fastdds_writers\.xml cannot be used .*reinstall pam-rigs"):
        transport.transport_environment({}, "shm")
    with pytest.raises(ConfigError, match=r"fastdds_udp_loopback\.xml cannot be used"):
        transport.transport_environment({}, "udp")
    with pytest.raises(ConfigError, match=r"fastdds_writers\.xml cannot be used"):
        transport.transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, "udp")


def test_an_installed_copy_of_our_profile_is_ours_not_the_users(tmp_path: Path) -> None:
    """The how-to's `ros2 run` lines (docs/howto/ros2_run.md) export the installed
    share/pam_rigs/config/fastdds copy: it is pam-rigs' own profile (taken for the user's, it would make
    pam-run refuse `udp`); a file of the same name but other content is the user's."""
    share = tmp_path / "share" / "pam_rigs" / "config" / "fastdds"
    share.mkdir(parents=True)
    copy = share / LOOPBACK_PROFILE.name
    copy.write_bytes(LOOPBACK_PROFILE.read_bytes())
    exported = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_DEFAULT_PROFILES_FILE": str(copy)}
    assert transport_environment(exported, "udp") == transport_environment({}, "udp")
    assert transport_environment(exported, "shm") == transport_environment({}, "shm")  # LOCALHOST, as that meant
    assert describe(exported) == "UDPv4 on the loopback (pam-rigs profile)"
    copy.write_text(LOOPBACK_PROFILE.read_text().replace("4194304", "8388608"))  # edited: the user's own now
    with pytest.raises(ConfigError, match="is set: unset it"):
        transport_environment({**exported, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, "udp")


def test_the_loopback_profile_is_well_formed_xml() -> None:
    """Fast DDS's parser (tinyxml2) accepts a `--` inside a comment; XML does not, nor do the tools
    that validate a profile against Fast DDS's XSD (expat here: a strict parser)."""
    ns = {"dds": "http://www.eprosima.com"}
    root = ElementTree.parse(LOOPBACK_PROFILE).getroot()  # ParseError on malformed XML
    participant = root.find("dds:profiles/dds:participant", ns)
    assert participant is not None and participant.get("is_default_profile") == "true"
    # both profiles give every writer the same 50 ms heartbeat (the writers' one holds nothing else)
    writers = ElementTree.parse(WRITERS_PROFILE).getroot()
    assert [e.tag.split("}")[1] for e in writers.find("dds:profiles", ns)] == ["data_writer"]
    blocks = [r.find("dds:profiles/dds:data_writer", ns) for r in (root, writers)]
    assert all(b is not None and b.get("is_default_profile") == "true" for b in blocks)
    assert ElementTree.tostring(blocks[0]) == ElementTree.tostring(blocks[1])
    period = blocks[0].find("dds:times/dds:heartbeat_period", ns)
    assert [period.findtext(f"dds:{key}", namespaces=ns) for key in ("sec", "nanosec")] == ["0", "50000000"]


def test_a_profile_of_the_users_own_is_refused_by_name_not_replaced() -> None:
    with pytest.raises(ConfigError, match=r"FASTDDS_DEFAULT_PROFILES_FILE=/etc/my_dds\.xml is set") as err:
        transport_environment({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}, "udp")
    assert err.value.key == "--transport" and "--transport shm" in str(err.value)
    assert transport_environment({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}, "shm")[
        "FASTDDS_DEFAULT_PROFILES_FILE"
    ] == ("/etc/my_dds.xml")
    with pytest.raises(ConfigError, match="unknown transport 'tcp'"):
        transport_environment({}, "tcp")


def test_the_record_names_a_profile_of_the_users_own() -> None:
    """With `shm` a user's FASTDDS_DEFAULT_PROFILES_FILE stays, and may set the transports (range SUBNET)
    or other QoS (LOCALHOST): context.json must say it was there."""
    own = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}
    wide = transport_environment({**own, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, "shm")
    assert describe(wide) == "DEFAULT (discovery range SUBNET), profile /etc/my_dds.xml"
    local = transport_environment(own, "shm")
    assert describe(local) == "shared memory + UDPv4 (rmw LOCALHOST), profile /etc/my_dds.xml"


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
    assert both["received"] > 500  # of ~1500 sent in the window (500 Hz, 3 s from the first)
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

    # the loopback profile left in the environment (a user's shell after the how-to's `ros2 run` lines) with
    # --transport shm and LOCALHOST: rmw's shared memory + UDP still (shared-memory wakes for most messages,
    # sockets on 0.0.0.0 and the host's address), and the record says so, not "UDPv4 on the loopback"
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
    """Both transports refuse it, one line, exit 2, before anything starts. OFF: the nodes never find each
    other (pam-run would wait > 150 s without a line); anything else: rcl warns in the node logs and takes
    LOCALHOST, so `--transport udp` would run shared memory + UDP while context.json says UDPv4."""
    for transport in ("shm", "udp"):
        with pytest.raises(ConfigError, match=rf"'{reach}' is not a range") as err:
            transport_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": reach}, transport)
        assert err.value.key == "ROS_AUTOMATIC_DISCOVERY_RANGE"


def test_pam_run_refuses_discovery_range_off_with_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(RIG),
            "--duration",
            "1",
            "--quiet",
            "--out",
            str(tmp_path / "r"),
        ],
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


def test_pam_run_warns_where_the_kernel_caps_udp_buffers_below_the_profiles(tmp_path: Path) -> None:
    """UDP alone needs socket buffers for a burst (measured: 208 KiB dropped 98-144 datagrams of five
    1 MB strings, and a stop after them came 3 s late); the kernel caps what the profile asks for."""
    rmem, wmem = tmp_path / "rmem_max", tmp_path / "wmem_max"
    rmem.write_text("212992\n")
    wmem.write_text("4194304\n")
    udp = transport_environment({}, "udp")
    warning = socket_buffer_warning(udp, (rmem, wmem))
    assert warning.startswith("warning: net.core.rmem_max=212992 B caps the UDP socket buffers below 4194304 B")
    assert (
        "sysctl -w net.core.rmem_max=4194304 net.core.wmem_max=4194304" in warning
        and "wmem_max=4194304 B" not in warning
    )
    assert socket_buffer_warning(transport_environment({}, "shm"), (rmem, wmem)) == ""  # shared memory: no burst loss
    rmem.write_text("4194304\n")
    assert socket_buffer_warning(udp, (rmem, wmem)) == ""
    assert socket_buffer_warning(udp, (tmp_path / "missing",)) == ""  # not Linux: nothing to say


def test_auto_takes_udp_where_the_kernel_allows_its_buffers_else_shm_and_says_why(tmp_path: Path) -> None:
    """pam-run's default `auto`: UDP alone only where a burst cannot overflow its socket buffers (the
    kernel caps them at rmem_max / wmem_max), and not over a profile of the user's own."""
    rmem, wmem = tmp_path / "rmem_max", tmp_path / "wmem_max"
    rmem.write_text("4194304\n")
    wmem.write_text("4194304\n")
    roomy = (rmem, wmem)
    assert choose("auto", {}, roomy) == "udp" and auto_note("auto", {}, roomy) == ""
    assert transport_environment({}, "auto", roomy) == transport_environment({}, "udp")
    rmem.write_text("212992\n")  # Ubuntu's default
    assert choose("auto", {}, roomy) == "shm"
    assert transport_environment({}, "auto", roomy) == transport_environment({}, "shm")
    note = auto_note("auto", {}, roomy)
    assert note.startswith("transport shm (shared memory + UDP): net.core.rmem_max=212992 is below the 4194304 B")
    assert "sysctl -w net.core.rmem_max=4194304 net.core.wmem_max=4194304" in note
    assert choose("auto", {}, (tmp_path / "missing",)) == "shm"  # not Linux: cannot tell, no loss
    assert (choose("udp", {}, roomy), choose("shm", {}, roomy), auto_note("udp", {}, roomy)) == ("udp", "shm", "")
    rmem.write_text("4194304\n")
    own = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}
    assert choose("auto", own, roomy) == "shm" and "FASTDDS_DEFAULT_PROFILES_FILE=/etc/my_dds.xml is kept" in (
        auto_note("auto", own, roomy)
    )
