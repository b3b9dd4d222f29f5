"""The Fast DDS transport of a run's nodes (`pam-run --transport`): the environment that gets it.

`auto` (the default): `udp` where the kernel lets the profile's 4 MiB socket buffers through
(net.core.rmem_max / wmem_max) and no profile of the user's own is set, else `shm`; pam-run says
when it takes `shm` and why.

`udp`: UDP alone. Where rmw_fastrtps leaves the transports to Fast DDS (discovery
range SUBNET or SYSTEM_DEFAULT, e.g. two hosts) FASTDDS_BUILTIN_TRANSPORTS=UDPv4 does it. For
LOCALHOST, pam-run's default range, rmw sets shared memory + UDP itself and ignores that variable
(rmw_fastrtps_shared_cpp `create_participant`): FASTDDS_BUILTIN_TRANSPORTS=UDPv4 alone would run
shared memory + UDP there (seen from the nodes' threads: every data message wakes their `dds.shm`
receive thread). So there the nodes get the range SUBNET and `fastdds_udp_loopback.xml`
as Fast DDS's default profile, which keeps them on this host as LOCALHOST does (UDP on 127.0.0.1
only, no multicast, localhost as the initial peer) with 4 MiB socket buffers; they still find, and
are found by, nodes started with LOCALHOST (the tests' attackers, a user's `ros2 topic echo`).

`shm`: Fast DDS's default transports (shared memory + UDP).

Why `auto` and not one of them: the measured costs below cut both ways.

Why UDP (measured 2026-12-14, 2-core AMD EPYC, docs/explanation/transport.md): with shared memory the
plant's `state` publish blocked off-CPU for 0.4-2 ms in 130-176 ticks of 8000 at 1 kHz (7 over
UDP), a SIGKILLed node can leave its readers deaf (eProsima/Fast-DDS issue #5469, seen here once)
and its segments stay in /dev/shm (1.1 GB here). What UDP needs: socket buffers large enough for a
burst (with the kernel's default 208 KiB, 5 strings of 1 MB dropped 98-144 datagrams and a stop
sent after them arrived 3 s late, at the writer's next heartbeat; with 4 MiB, none and 3 ms), so
`socket_buffer_warning` says when the kernel caps them lower. Every run's writers send a heartbeat
every 50 ms instead of Fast DDS's 3 s (WRITERS_PROFILE, and the same block in LOOPBACK_PROFILE).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from pam_interfaces.config import ConfigError

LOOPBACK_PROFILE = Path(__file__).with_name("fastdds_udp_loopback.xml")
# Every other run's profile: the writers' heartbeat alone (50 ms; also in LOOPBACK_PROFILE). Fast DDS's
# 3 s default leaves reliable readers' acknowledgements (and a lost datagram's repair) up to 3 s away: the
# regulator/emergency_stop service, which waits 0.2 s for the plant's, would answer "NOT yet acknowledged"
# in every realtime run (measured: a writer's wait_for_all_acked after a 1 kHz burst of 500 takes
# 705-2391 ms, 8 of 8; with the profile 2-50 ms, over UDP and over shared memory alike; a lone message
# 54-61 ms, the service's own wait a median 39-41 ms, max 63 ms).
WRITERS_PROFILE = Path(__file__).with_name("fastdds_writers.xml")
PROFILES = (LOOPBACK_PROFILE, WRITERS_PROFILE)
BUILTIN = {"udp": "UDPv4", "shm": "DEFAULT"}  # FASTDDS_BUILTIN_TRANSPORTS per --transport
CHOICES = ("auto", *BUILTIN)
DEFAULT_TRANSPORT = "auto"  # udp where the kernel lets its socket buffers through, else shm (`choose`)
SOCKET_BUFFER_BYTES = 4 * 1024 * 1024  # what the profile asks for (fastdds_udp_loopback.xml)
KERNEL_LIMITS = (Path("/proc/sys/net/core/rmem_max"), Path("/proc/sys/net/core/wmem_max"))
# the environment a node's participant reads for its transports and discovery
VARIABLES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "FASTDDS_DEFAULT_PROFILES_FILE")
# The discovery ranges a graph of processes runs with. Refused (measured): OFF (the nodes never
# find each other: pam-run would wait > 150 s, no line); any other value, which rcl reads as
# LOCALHOST with a warning in the node logs (so `udp` would run shared memory + UDP, recorded as UDPv4).
# Empty counts as unset (pam-run's LOCALHOST): rcl would take SUBNET, and a spy in another network
# namespace receives 1542 (shm) / 1704 (udp) of the run's states.
RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")


def our_profile(env: Mapping[str, str]) -> Path | None:
    """Which of PROFILES the environment's FASTDDS_DEFAULT_PROFILES_FILE is: that path, or a copy of it (the
    installed `share/pam_rigs/config/fastdds/` one that the how-to's `ros2 run` lines export: counted as the
    user's own, it would make pam-run refuse `udp`); None where it is none of them."""
    profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
    if not profile:
        return None
    path = Path(profile)
    for ours in PROFILES:
        if path == ours:
            return ours
        try:
            if path.name == ours.name and path.read_bytes() == ours.read_bytes():
                return ours
        except OSError:
            continue
    return None


def user_profile(env: Mapping[str, str]) -> str:
    """The FASTDDS_DEFAULT_PROFILES_FILE of the user's own ('' where none, or one of pam-rigs' PROFILES)."""
    return "" if our_profile(env) is not None else env.get("FASTDDS_DEFAULT_PROFILES_FILE", "")


def _ours(profile: Path) -> str:
    """`profile` (one of PROFILES) as the variable's value; ConfigError where it is missing or not well-formed
    XML (the package installed without it, a damaged copy): Fast DDS then logs an XMLPARSER error in each
    node's log and runs with its defaults, i.e. without the 50 ms heartbeat (the emergency-stop service
    answers "NOT yet acknowledged" after its whole wait, 4 of 4 calls) and, for the loopback profile, with
    UDP on every interface (a node in another network namespace receives 956 states of a `udp` run whose
    context.json says "UDPv4 on the loopback")."""
    from xml.etree import ElementTree

    try:
        ElementTree.parse(profile)
    except (OSError, ElementTree.ParseError) as err:
        raise ConfigError(
            "--transport",
            f"pam-rigs' Fast DDS profile {profile} cannot be used ({err}): without it Fast DDS runs with its "
            "defaults; reinstall pam-rigs",
        ) from None
    return str(profile)


def _sysctl_raise(limits: tuple[Path, ...] | None) -> str:
    """The `sysctl -w` arguments that let the profile's socket buffers through."""
    return " ".join(f"net.core.{path.name}={SOCKET_BUFFER_BYTES}" for path in limits or KERNEL_LIMITS)


def low_buffer_limits(limits: tuple[Path, ...] | None = None) -> list[str]:
    """The kernel's socket buffer limits below SOCKET_BUFFER_BYTES, as `net.core.X=value`; a limit
    that cannot be read (not Linux) counts as low, as `net.core.X unreadable`."""
    low = []
    for path in limits or KERNEL_LIMITS:
        try:
            value = int(path.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            low.append(f"net.core.{path.name} unreadable")
            continue
        if value < SOCKET_BUFFER_BYTES:
            low.append(f"net.core.{path.name}={value}")
    return low


def choose(transport: str, env: Mapping[str, str], limits: tuple[Path, ...] | None = None) -> str:
    """`auto`: udp where the kernel lets the profile's socket buffers through (a burst then drops
    nothing) and no profile of the user's own is set, else shm; `udp` and `shm` as they are."""
    if transport != "auto":
        return transport
    if user_profile(env):
        return "shm"  # the user's profile stays in effect
    return "shm" if low_buffer_limits(limits) else "udp"


def auto_note(transport: str, env: Mapping[str, str], limits: tuple[Path, ...] | None = None) -> str:
    """Why `auto` took shm ('' when it took udp, or the transport was named)."""
    if transport != "auto" or choose(transport, env, limits) == "udp":
        return ""
    if own := user_profile(env):
        return f"transport shm (shared memory + UDP): FASTDDS_DEFAULT_PROFILES_FILE={own} is kept"
    return (
        f"transport shm (shared memory + UDP): {', '.join(low_buffer_limits(limits))} is below the "
        f"{SOCKET_BUFFER_BYTES} B socket buffers UDP alone needs for a burst (sudo sysctl -w {_sysctl_raise(limits)} "
        "lets it run UDP alone; --transport udp|shm chooses)"
    )


def transport_environment(
    env: Mapping[str, str], transport: str, limits: tuple[Path, ...] | None = None
) -> dict[str, str]:
    """`env` with the variables that give the nodes `transport` (one of CHOICES, `auto` resolved by
    `choose`); the discovery range defaults to LOCALHOST. ConfigError where a profile of the user's
    own would have to be replaced, or the range is not one of RANGES."""
    if transport not in CHOICES:
        raise ConfigError("--transport", f"unknown transport {transport!r}: one of {', '.join(CHOICES)}")
    transport = choose(transport, env, limits)
    out = dict(env)
    reach = out.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "LOCALHOST"  # empty = unset, see RANGES
    if reach not in RANGES:
        raise ConfigError(
            "ROS_AUTOMATIC_DISCOVERY_RANGE",
            f"{reach!r} is not a range a run's nodes can find each other with: one of {', '.join(RANGES)}"
            + (" (OFF: no discovery at all)" if reach == "OFF" else " (rcl would assume LOCALHOST)"),
        )
    if reach == "SUBNET" and our_profile(out) == LOOPBACK_PROFILE:
        # a run's own environment (benches, the how-to's `ros2 run` lines): that SUBNET was the profile's
        reach = "LOCALHOST"
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = reach
    out["FASTDDS_BUILTIN_TRANSPORTS"] = BUILTIN[transport]
    if transport == "udp" and out["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
        if own := user_profile(out):
            raise ConfigError(
                "--transport",
                f"udp on this host needs pam-rigs' Fast DDS profile ({LOOPBACK_PROFILE.name}), but "
                f"FASTDDS_DEFAULT_PROFILES_FILE={own} is set: unset it, or run with --transport shm "
                "(Fast DDS's default transports, and your profile)",
            )
        out["FASTDDS_DEFAULT_PROFILES_FILE"] = _ours(LOOPBACK_PROFILE)
        out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"  # rmw leaves the transports to the profile
    elif not user_profile(out):
        out["FASTDDS_DEFAULT_PROFILES_FILE"] = _ours(WRITERS_PROFILE)  # ours (or none) -> the heartbeat alone
    return out


def describe(env: Mapping[str, str]) -> str:
    """What transport and reach these variables give (context.json, the run's record), with a
    profile of the user's own named: it may set the transports, or other QoS."""
    reach = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT")
    own = user_profile(env)  # ours under LOCALHOST sets nothing rmw keeps: not named
    if reach == "LOCALHOST":  # rmw's own transports for that range, whatever profile is set (measured: the
        described = "shared memory + UDPv4 (rmw LOCALHOST)"  # loopback profile with LOCALHOST still woke dds.shm)
    elif our_profile(env) == LOOPBACK_PROFILE:
        return "UDPv4 on the loopback (pam-rigs profile)"
    else:
        described = f"{env.get('FASTDDS_BUILTIN_TRANSPORTS', 'DEFAULT')} (discovery range {reach})"
    return f"{described}, profile {own}" if own else described


def socket_buffer_warning(env: Mapping[str, str], limits: tuple[Path, ...] | None = None) -> str:
    """'' unless the nodes run UDP alone and the kernel caps socket buffers below SOCKET_BUFFER_BYTES
    (then bursts can drop datagrams, each repaired only at its writer's next heartbeat: 50 ms with
    pam-rigs' profiles, 3 s with Fast DDS's default)."""
    if env.get("FASTDDS_BUILTIN_TRANSPORTS") != BUILTIN["udp"]:
        return ""
    low = [limit for limit in low_buffer_limits(limits) if "=" in limit]  # unreadable: nothing known to say
    if not low:
        return ""
    return (
        f"warning: {', '.join(low)} B caps the UDP socket buffers below {SOCKET_BUFFER_BYTES} B: a burst of "
        f"messages can drop datagrams (an emergency stop too), each repaired only at its writer's next heartbeat; "
        f"raise them (sudo sysctl -w {_sysctl_raise(limits)}) or run with --transport shm"
    )
