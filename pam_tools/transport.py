"""The Fast DDS transport of a run's nodes (`pam-run --transport`): the environment that gets it.

`shm` (the default): Fast DDS's default transports. With pam-run's default discovery range
LOCALHOST, rmw_fastrtps sets them itself: shared memory + UDP (rmw_fastrtps_shared_cpp
`create_participant`). Every run and test up to session 8 ran so, although pam-run said "UDP
only": it set FASTDDS_BUILTIN_TRANSPORTS=UDPv4, which rmw ignores for LOCALHOST (measured from
the nodes' threads: every data message woke their `dds.shm` receive thread).

`udp`: UDP alone. Where rmw leaves the transports to Fast DDS (range SUBNET or SYSTEM_DEFAULT,
e.g. two hosts) FASTDDS_BUILTIN_TRANSPORTS=UDPv4 does it. On one host (LOCALHOST) the nodes get
the range SUBNET and `fastdds_udp_loopback.xml` as Fast DDS's default profile, which keeps them on
this host as LOCALHOST does (UDP on 127.0.0.1 only, no multicast): they still find, and are found
by, nodes started with LOCALHOST (the tests' attackers, a user's `ros2 topic echo`).

Why not UDP by default (measured 2026-12-14, 2-core AMD EPYC): shared memory can leave a killed
node's readers deaf (eProsima/Fast-DDS issue #5469; seen once here: the recorder heard nothing
more after the fault suite killed the controller) and leaves its segments in /dev/shm (5518
`fastdds_*` files, 1.1 GB here, from killed runs); but over UDP a burst overflows the receiving
socket (23 datagrams dropped, `RcvbufErrors`, in one idle run of the attack test: its 1 MB
select_controller string), and a reliable writer repairs a loss only at its next heartbeat, up to
3 s later (Fast DDS's default period): once, under the full suite, a stray's emergency stop sent
over UDP had not arrived 0.3 s later. Shared memory drops nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from pam_interfaces.config import ConfigError

LOOPBACK_PROFILE = Path(__file__).with_name("fastdds_udp_loopback.xml")
BUILTIN = {"shm": "DEFAULT", "udp": "UDPv4"}  # FASTDDS_BUILTIN_TRANSPORTS per --transport
DEFAULT_TRANSPORT = "shm"
# the environment a node's participant reads for its transports and discovery
VARIABLES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "FASTDDS_DEFAULT_PROFILES_FILE")
# The discovery ranges a graph of processes runs with. Refused (measured, session 9): OFF (the nodes
# never find each other: pam-run waited > 150 s, no line); any other value, which rcl reads as
# LOCALHOST with a warning in the node logs (so `udp` ran shared memory + UDP, recorded as UDPv4).
# Empty counts as unset (pam-run's LOCALHOST): rcl would take SUBNET, and a spy in another network
# namespace received 1542 (shm) / 1704 (udp) of the run's states.
RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")


def transport_environment(env: Mapping[str, str], transport: str) -> dict[str, str]:
    """`env` with the variables that give the nodes `transport` (a key of BUILTIN); the discovery
    range defaults to LOCALHOST. ConfigError where a profile of the user's own would have to be
    replaced, or the range is not one of RANGES."""
    if transport not in BUILTIN:
        raise ConfigError("--transport", f"unknown transport {transport!r}: one of {', '.join(BUILTIN)}")
    out = dict(env)
    reach = out.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "LOCALHOST"  # empty = unset, see RANGES
    if reach not in RANGES:
        raise ConfigError(
            "ROS_AUTOMATIC_DISCOVERY_RANGE",
            f"{reach!r} is not a range a run's nodes can find each other with: one of {', '.join(RANGES)}"
            + (" (OFF: no discovery at all)" if reach == "OFF" else " (rcl would assume LOCALHOST)"),
        )
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = reach
    out["FASTDDS_BUILTIN_TRANSPORTS"] = BUILTIN[transport]
    if transport == "udp" and out["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
        own = out.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
        if own and Path(own) != LOOPBACK_PROFILE:
            raise ConfigError(
                "--transport",
                f"udp on this host needs pam-rigs' Fast DDS profile ({LOOPBACK_PROFILE.name}), but "
                f"FASTDDS_DEFAULT_PROFILES_FILE={own} is set: unset it, or run with --transport shm "
                "(Fast DDS's default transports, and your profile)",
            )
        out["FASTDDS_DEFAULT_PROFILES_FILE"] = str(LOOPBACK_PROFILE)
        out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"  # rmw leaves the transports to the profile
    return out


def describe(env: Mapping[str, str]) -> str:
    """What transport and reach these variables give (context.json, the run's record)."""
    reach = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT")
    if reach == "LOCALHOST":  # rmw's own transports for that range, whatever profile is set (measured: the
        return "shared memory + UDPv4 (rmw LOCALHOST)"  # loopback profile with LOCALHOST still woke dds.shm)
    if env.get("FASTDDS_DEFAULT_PROFILES_FILE") == str(LOOPBACK_PROFILE):
        return "UDPv4 on the loopback (pam-rigs profile)"
    builtin = env.get("FASTDDS_BUILTIN_TRANSPORTS", "DEFAULT")
    return f"{builtin} (discovery range {reach})"
