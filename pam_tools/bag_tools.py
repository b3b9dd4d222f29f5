"""`pam-bag`: inspect and repair rosbag2/MCAP directories, in pure Python.

    pam-bag info <bag>       topics, counts, duration, run context
    pam-bag repair <bag>     rebuild a killed recorder's bag so AnyReader opens it

A SIGKILLed recorder leaves an MCAP without summary and footer and no metadata.yaml.
`repair` reads every complete record (chunks decompressed) until the truncation, writes a
new MCAP with the same schemas, channels and messages, and a metadata.yaml with the counts;
the damaged file is kept as `<name>.damaged`. A chunk cut off mid-write is lost: at most
the recorder's flush period (0.5 s by default).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from pam_tools.bag import write_metadata


def _mcap_file(bag: Path) -> Path:
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in {bag}")
    return files[0]


def salvage(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Message], list[Metadata], bool]:
    """Every complete record of an MCAP file, and whether the file ended cleanly."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: list[Metadata] = []
    complete = True
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Metadata):
                    metadata.append(record)
        except Exception:  # truncated record or chunk: everything before it is kept
            complete = False
    return schemas, channels, messages, metadata, complete


def repair(bag: Path) -> dict[str, int]:
    """Rewrite the bag's MCAP and metadata.yaml from what survived; returns message counts per topic."""
    path = _mcap_file(bag)
    schemas, channels, messages, metadata, complete = salvage(path)
    damaged = path.with_suffix(".mcap.damaged")
    path.replace(damaged)
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="pam_rigs bag repair")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                    dict(c.metadata)) for cid, c in channels.items()}
        for record in metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        counts = dict.fromkeys(channels, 0)
        messages.sort(key=lambda m: m.log_time)
        for message in messages:
            writer.add_message(channel_ids[message.channel_id], message.log_time, message.data,
                               message.publish_time, message.sequence)
            counts[message.channel_id] += 1
        writer.finish()
    custom = next((dict(m.metadata) for m in metadata if m.name == "pam_rigs.run"), {})
    custom["repaired"] = "true" if not complete else "false"
    topics = []
    for cid, channel in channels.items():
        qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "[]")) or []
        topics.append((channel.topic, schemas[channel.schema_id].name, qos, counts[cid]))
    start = messages[0].log_time if messages else 0
    end = messages[-1].log_time if messages else 0
    write_metadata(bag, [path.name], start, end, topics, custom)
    return {channels[cid].topic: n for cid, n in counts.items()}


def info(bag: Path) -> str:
    from pam_tools.bag import bag_context, iter_counts

    lines = [f"bag: {bag}"]
    for topic, count in iter_counts(bag):
        lines.append(f"  {topic}: {count}")
    context = bag_context(bag)
    for key in ("controller", "scenario", "rig_file", "git_describe", "wall_start_time", "repaired"):
        if key in context:
            lines.append(f"  {key}: {context[key]}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="pam-bag", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("info", "repair"):
        sub.add_parser(name).add_argument("bag", type=Path)
    args = parser.parse_args(argv)
    try:
        if args.command == "repair":
            counts = repair(args.bag)
            print(f"repaired {args.bag}: {sum(counts.values())} messages kept")
        print(info(args.bag))
    except (OSError, ValueError) as err:
        print(f"pam-bag: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
