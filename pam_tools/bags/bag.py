"""rosbag2 directories with MCAP storage: write (crash-tolerant chunks) and read back.

Layout: `<dir>/metadata.yaml` + `<dir>/<dir name>_0.mcap`, the files `ros2 bag record -s
mcap` writes. Schemas are embedded as ros2msg text, so Foxglove, `ros2 bag` and
rosbags' AnyReader open them. The recorder flushes a chunk at least every
`flush_period_s`, so a killed recorder loses at most that much data.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

ROS_DISTRO = "kilted"
BAG_VERSION = 9
COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


def message_definition(msg_type: str) -> str:
    """ros2msg text of a message type with its dependencies, as MCAP schemas hold it."""
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_KILTED).generate_msgdef(msg_type, ros_version=2)
    return text


def qos_profiles(reliable: bool, transient_local: bool, depth: int) -> list[dict[str, Any]]:
    """offered_qos_profiles as rosbag2 writes them (metadata version 9)."""
    never = {"sec": 2147483647, "nsec": 4294967295}  # rosbag2's "default" durations
    return [
        {
            "history": "keep_last",
            "depth": depth,
            "reliability": "reliable" if reliable else "best_effort",
            "durability": "transient_local" if transient_local else "volatile",
            "deadline": never,
            "lifespan": never,
            "liveliness": "automatic",
            "liveliness_lease_duration": never,
            "avoid_ros_namespace_conventions": False,
        }
    ]


@dataclass
class _Topic:
    name: str
    msg_type: str
    qos: list[dict[str, Any]]
    channel_id: int
    count: int = 0


@dataclass
class BagWriter:
    """Writes one rosbag2/MCAP directory; `close()` completes summary and metadata.yaml."""

    directory: Path
    compression: str = "zstd"
    chunk_size: int = 256 * 1024
    custom_data: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSION:
            raise ValueError(f"bag compression must be one of {', '.join(COMPRESSION)}, got {self.compression!r}")
        self.directory = Path(self.directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        # Never into an existing bag (as `ros2 bag record` refuses an existing folder): a second
        # `ros2 launch` in the same working directory (bag_directory default `bag`) would
        # truncate the first run's MCAP. "xb" makes it race-free against a second recorder.
        kept = sorted(p.name for p in self.directory.iterdir() if ".mcap" in p.name or p.name == "metadata.yaml")
        if kept:
            raise FileExistsError(
                errno.EEXIST, f"already holds a bag ({kept[0]}); nothing was overwritten", str(self.directory)
            )
        self.mcap_name = f"{self.directory.name}_0.mcap"
        self._lock = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        fcntl.flock(self._lock, fcntl.LOCK_EX)  # `pam-bag repair` refuses a bag that is being written
        self._stream = (self.directory / self.mcap_name).open("xb")
        self._writer = Writer(self._stream, chunk_size=self.chunk_size, compression=COMPRESSION[self.compression])
        self._writer.start(profile="ros2", library="pam_rigs")
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False

    def add_topic(self, name: str, msg_type: str, qos: list[dict[str, Any]]) -> None:
        """Register a topic (idempotent)."""
        if name in self.topics:
            return
        if msg_type not in self._schemas:
            self._schemas[msg_type] = self._writer.register_schema(
                name=msg_type, encoding="ros2msg", data=message_definition(msg_type).encode()
            )
        channel = self._writer.register_channel(
            topic=name,
            message_encoding="cdr",
            schema_id=self._schemas[msg_type],
            metadata={"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False)},
        )
        self.topics[name] = _Topic(name, msg_type, qos, channel)

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Append one serialized (CDR) message."""
        entry = self.topics[topic]
        self._writer.add_message(
            channel_id=entry.channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=entry.count
        )
        entry.count += 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """An MCAP metadata record (run context: rig YAML, parameters, versions)."""
        self._writer.add_metadata(name, dict(values))

    def flush(self) -> None:
        """Finish the open chunk and push it to the file (bounds what a crash loses)."""
        self._writer.flush()

    def abandon(self) -> None:
        """After a write error: close the file without summary (what survives, `pam-bag repair` reads)."""
        self.closed = True
        with contextlib.suppress(OSError):  # the unwritten tail is lost; records written before it stay
            self._stream.close()
        self._unlock()

    def _unlock(self) -> None:
        if self._lock >= 0:
            os.close(self._lock)
            self._lock = -1

    def close(self) -> None:
        """Write the MCAP summary and footer, then metadata.yaml."""
        if self.closed:
            return
        self._writer.finish()
        self._stream.close()
        self.closed = True
        write_metadata(
            self.directory,
            [self.mcap_name],
            self.start_ns or 0,
            self.end_ns,
            [(t.name, t.msg_type, t.qos, t.count) for t in self.topics.values()],
            self.custom_data,
        )
        self._unlock()


def write_metadata(
    directory: Path,
    files: list[str],
    start_ns: int,
    end_ns: int,
    topics: list[tuple[str, str, list[dict[str, Any]], int]],
    custom_data: Mapping[str, str],
    file_name: str = "metadata.yaml",
) -> None:
    """metadata.yaml of a rosbag2 directory (version 9, MCAP storage); `file_name` to write it aside."""
    total = sum(t[3] for t in topics)
    duration = max(end_ns - start_ns, 0) if total else 0
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns if total else 0},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": msg_type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos,
                    "type_description_hash": "",
                },
                "message_count": count,
            }
            for name, msg_type, qos, count in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": files,
        "files": [
            {
                "path": f,
                "starting_time": {"nanoseconds_since_epoch": start_ns if total else 0},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
            for f in files
        ],
        "custom_data": dict(custom_data),
        "ros_distro": ROS_DISTRO,
    }
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
    (directory / file_name).write_text(text)


@dataclass
class Series:
    """One topic of a bag, deserialized: log times (ns) and messages."""

    times_ns: list[int]
    messages: list[Any]


def read_topics(bag: str | Path, wanted: list[str] | None = None) -> dict[str, Series]:
    """All (or `wanted`) topics of a rosbag2 directory, via rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    series: dict[str, Series] = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for connection, timestamp, raw in reader.messages(connections=connections):
            entry = series.setdefault(connection.topic, Series([], []))
            entry.times_ns.append(timestamp)
            entry.messages.append(reader.deserialize(raw, connection.msgtype))
    return series


def bag_context(bag: str | Path) -> dict[str, Any]:
    """The run context a pam-rigs recorder stored in metadata.yaml (custom_data)."""
    info = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = info.get("custom_data") or {}
    return {k: json.loads(v) if k.endswith("_json") else v for k, v in custom.items()}


def iter_counts(bag: str | Path) -> Iterator[tuple[str, int]]:
    """(topic, message count) from metadata.yaml."""
    info = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for entry in info["topics_with_message_count"]:
        yield entry["topic_metadata"]["name"], entry["message_count"]
