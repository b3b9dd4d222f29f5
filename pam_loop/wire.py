"""The loop's per-tick messages as serialized CDR bytes, built without message objects.

`rclpy.Publisher.publish` takes serialized bytes as well as a message; building a JointState object
(its setters check every field) and converting it for the middleware cost 15-20 us per message here,
packing the same bytes with `struct` a few us. At 1 kHz the publishing thread sends five such
messages per tick and shares the GIL with the loop thread, so what it does not spend the loop gets.
The layout is plain CDR, little endian (the encapsulation rmw_fastrtps writes for ROS 2 messages):
4 bytes of header, then each field aligned to its size relative to the end of that header.
`test/pam_loop/test_wire.py` checks every builder against `rclpy.serialization.serialize_message`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian, no options
NS_PER_S = 1_000_000_000


class CdrWriter:
    """Appends CDR fields with their alignment."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0  # bytes after the encapsulation header

    def _align(self, n: int) -> None:
        pad = -self.size % n
        if pad:
            self.parts.append(b"\x00" * pad)
            self.size += pad

    def _put(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)

    def time(self, t_ns: int) -> None:
        """builtin_interfaces/Time (int32 sec, uint32 nanosec)."""
        sec, nanosec = divmod(t_ns, NS_PER_S)
        self._align(4)
        self._put(struct.pack("<iI", sec, nanosec))

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self._align(4)
        self._put(struct.pack("<I", len(data)) + data)

    def strings(self, texts: Sequence[str]) -> None:
        self._align(4)
        self._put(struct.pack("<I", len(texts)))
        for text in texts:
            self.string(text)

    def doubles(self, values: Sequence[float]) -> None:
        self._align(4)
        self._put(struct.pack("<I", len(values)))
        if values:
            self._align(8)
            self._put(struct.pack(f"<{len(values)}d", *values))

    def count(self, n: int) -> None:
        self._align(4)
        self._put(struct.pack("<I", n))

    def bytes(self) -> bytes:
        return ENCAPSULATION + b"".join(self.parts)


def joint_state(
    t_ns: int,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
    frame_id: str = "",
) -> bytes:
    """sensor_msgs/JointState: header (stamp, frame_id), name, position, velocity, effort."""
    w = CdrWriter()
    w.time(t_ns)
    w.string(frame_id)
    w.strings(names)
    w.doubles(position)
    w.doubles(velocity)
    w.doubles(effort)
    return w.bytes()


def pressures(t_ns: int, chambers: Sequence[str], pressures_pa: Sequence[float], source: str = "") -> bytes:
    """What `pam_interfaces.messages.pressures_msg` builds (effort = gauge pressures [Pa]), serialized."""
    return joint_state(t_ns, chambers, (), (), pressures_pa, source)


def reference(
    t_ns: int,
    outputs: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    acceleration: Sequence[float],
) -> bytes:
    """What `pam_interfaces.messages.reference_msg` builds: one trajectory point, serialized."""
    w = CdrWriter()
    w.time(t_ns)
    w.string("")
    w.strings(outputs)
    w.count(1)  # points
    w.doubles(position)
    w.doubles(velocity)
    w.doubles(acceleration)
    w.doubles(())  # effort
    w.time(0)  # time_from_start (builtin_interfaces/Duration: int32 sec, uint32 nanosec)
    return w.bytes()


def clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock."""
    w = CdrWriter()
    w.time(t_ns)
    return w.bytes()
