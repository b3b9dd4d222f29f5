"""`pam-bag`: verify, inspect and repair rosbag2/MCAP directories, in pure Python.

    pam-bag info <bag>       verify the MCAP (magic, CRCs, summary, counts), then topics and run context
    pam-bag repair <bag>     rebuild a killed recorder's bag so AnyReader opens it

`info` reads the whole MCAP with CRC checks before it shows any count: a file cut short
(SIGKILL, a full disk) is reported as "truncated", one with a bad CRC, a wrong magic, an
impossible record or counts that disagree with metadata.yaml as "damaged" (exit 1 for both).

A SIGKILLed recorder leaves an MCAP without summary and footer and no metadata.yaml.
`repair` reads every complete record (chunks decompressed) until the truncation and writes a
new MCAP with the same schemas, channels and messages aside (`<name>.mcap.repairing`),
reads it back to verify it, and only then renames: the original becomes `<name>.mcap.damaged`
(an existing `.damaged` copy is never overwritten: the next free `.damaged.N` is used) and
metadata.yaml is written the same way. On any error (a full disk) the partial output is
removed, the original stays as it was and the exit code is 1. A chunk cut off mid-write is
lost: at most the recorder's flush period (0.5 s by default). A complete MCAP is not
rewritten (only a missing metadata.yaml is).

Long because: scan, info, verify and repair are one reading of an MCAP's integrity (intact,
truncated, damaged) that must agree across the four.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import stat
import sys
import typing
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema, Statistics
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType, Writer

from pam_tools.bags.bag import write_metadata
from pam_tools.cli import OneLineParser


class BagError(Exception):
    """A bag that cannot be used as asked (truncated, damaged, without schemas): one line, exit 2."""


class StorageError(Exception):
    """Writing the repaired bag failed (a full disk); the input is untouched: one line, exit 1."""


def _mcap_file(bag: Path) -> Path:
    if not bag.is_dir():
        raise FileNotFoundError(f"{bag} is not a bag directory")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in {bag}")
    return files[0]


@dataclass
class Scan:
    """What reading an MCAP file to its end found."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    counts: Counter[int] = field(default_factory=Counter)  # messages per channel id
    statistics: Statistics | None = None
    status: str = "intact"  # intact | truncated | damaged
    detail: str = ""

    @property
    def complete(self) -> bool:
        return self.status == "intact"


def scan(path: Path, keep_messages: bool = False) -> Scan:
    """Read every record of `path` with CRC checks; the status says where and why it stopped.

    Bounded by the file: no record may claim more bytes than the file has.
    """
    result = Scan()
    mode = path.stat().st_mode
    if not stat.S_ISREG(mode):  # a FIFO would block the read forever, a device never end
        result.status, result.detail = "damaged", "not a regular file"
        return result
    size = path.stat().st_size
    footer = False
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True, record_size_limit=max(size, 1)).records:
                footer = _take_record(result, record, keep_messages) or footer
        except EndOfFile:
            result.status, result.detail = "truncated", "the file ends inside a record"
        except CRCValidationError as err:
            result.status, result.detail = "damaged", str(err)
        except McapError as err:
            result.status, result.detail = "damaged", f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        except Exception as err:  # a record cut off by the end of the file, or corrupt inside
            if stream.tell() >= size:
                result.status, result.detail = "truncated", "the file ends inside a record"
            else:
                result.status, result.detail = "damaged", f"unreadable record: {type(err).__name__}: {err}"
    _check_summary(result, footer)
    return result


def _take_record(result: Scan, record: object, keep_messages: bool) -> bool:
    """File one record into `result`; True for the footer."""
    if isinstance(record, Schema):
        result.schemas[record.id] = record
    elif isinstance(record, Channel):
        result.channels[record.id] = record
    elif isinstance(record, Message):
        result.counts[record.channel_id] += 1
        if keep_messages:
            result.messages.append(record)
    elif isinstance(record, Metadata):
        result.metadata.append(record)
    elif isinstance(record, Statistics):
        result.statistics = record
    return isinstance(record, Footer)


def _check_summary(result: Scan, footer: bool) -> None:
    """A file read to its end without error is truncated without a footer, damaged if its counts disagree."""
    if result.status == "intact" and not footer:
        result.status, result.detail = "truncated", "no summary and footer"
    if result.status == "intact" and result.statistics is not None:
        stated = dict(result.statistics.channel_message_counts)
        if stated != {cid: n for cid, n in result.counts.items() if n}:
            result.status, result.detail = "damaged", "its summary's message counts differ from its messages"


def _topics(result: Scan) -> list[tuple[str, str, list, int]]:
    topics = []
    for cid, channel in result.channels.items():
        if channel.schema_id not in result.schemas:
            raise BagError(
                f"channel {channel.topic} has no schema (id {channel.schema_id}): a rosbag2 bag "
                "needs each topic's message type; cannot rebuild it"
            )
        qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "[]")) or []
        topics.append((channel.topic, result.schemas[channel.schema_id].name, qos, result.counts[cid]))
    return topics


def _free_name(path: Path) -> Path:
    """`path`, or `path.N` for the first N that does not exist yet: a kept copy is never replaced."""
    if not path.exists():
        return path
    n = 1
    while path.with_name(f"{path.name}.{n}").exists():
        n += 1
    return path.with_name(f"{path.name}.{n}")


def _write_aside(path: Path, write: Callable[[typing.BinaryIO], None]) -> None:
    """Run `write(stream)` into `path` and fsync it; on any error remove what was written, re-raise."""
    with contextlib.suppress(FileNotFoundError):  # a stale one of a killed repair, or a planted symlink
        path.unlink()
    try:
        with path.open("xb") as stream:  # new file: never written through a symlink
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            path.unlink()
        raise


@contextlib.contextmanager
def exclusive(bag: Path) -> typing.Iterator[None]:
    """Hold the bag directory's flock: refused (BagError) while a recorder writes it or another repair runs.

    The recorder (BagWriter) holds the same lock while it writes; without it a repair could rename
    a live recording to `.damaged` under the recorder, and two repairs write into one `.repairing`.
    """
    try:
        fd = os.open(bag, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as err:
        raise BagError(f"{bag}: {err.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise BagError(
            f"{bag} is in use (a recorder is writing it, or another pam-bag repair runs); "
            "nothing was changed, try again once it is done"
        ) from None
    try:
        yield
    finally:
        os.close(fd)


def repair(bag: Path) -> dict[str, int]:
    """Rebuild under the bag's lock (see `exclusive`); see `_repair`."""
    _mcap_file(bag)
    with exclusive(bag):
        return _repair(bag)


def _repair(bag: Path) -> dict[str, int]:
    """Rebuild the bag's MCAP and metadata.yaml from what survived; returns message counts per topic.

    Never destroys its input: see the module docstring. Raises BagError (nothing to rebuild a
    bag from) or OSError (e.g. no space; the original is untouched).
    """
    path = _mcap_file(bag)
    result = scan(path, keep_messages=True)
    if result.status == "damaged" and not result.messages:
        raise BagError(f"{path.name} is damaged before its first message ({result.detail}); nothing to repair")
    if not result.channels:
        raise BagError(f"{path.name} holds no channel (no topic): nothing to repair")
    topics = _topics(result)  # refuses channels without schema before anything is written
    custom = next((dict(m.metadata) for m in result.metadata if m.name == "pam_rigs.run"), {})
    was_repaired = any(m.name == "pam_rigs.repair" for m in result.metadata)
    custom["repaired"] = "false" if result.complete and not was_repaired else "true"
    messages = sorted(result.messages, key=lambda m: m.log_time)
    start = messages[0].log_time if messages else 0
    end = messages[-1].log_time if messages else 0
    counts = {result.channels[cid].topic: result.counts[cid] for cid in result.channels}
    if result.complete:  # nothing lost: keep the file, (re)write only metadata.yaml
        try:
            _replace_metadata(bag, path.name, start, end, topics, custom)
        except OSError as err:
            raise StorageError(f"cannot write {bag / 'metadata.yaml'}: {err.strerror or err}") from None
        return counts

    write = _rebuilt_mcap(result, messages, was_repaired)
    aside = path.with_name(f"{path.name}.repairing")
    try:
        _write_aside(aside, write)
    except OSError as err:
        raise StorageError(
            f"cannot write the repaired copy {aside}: {err.strerror or err}; {path.name} is untouched"
        ) from None
    _verify_rebuilt(aside, counts, path.name)
    try:  # before the renames: a full disk fails here, with the original still in place
        _replace_metadata(bag, path.name, start, end, topics, custom)
    except OSError as err:
        aside.unlink()
        raise StorageError(
            f"cannot write {bag / 'metadata.yaml'}: {err.strerror or err}; {path.name} is untouched"
        ) from None
    path.replace(_free_name(path.with_name(f"{path.name}.damaged")))
    aside.replace(path)
    return counts


def _rebuilt_mcap(result: Scan, messages: list[Message], was_repaired: bool) -> Callable[[typing.BinaryIO], None]:
    """What writes the rebuilt MCAP: the scan's schemas, channels and metadata, a repair mark, `messages`."""

    def write(stream: typing.BinaryIO) -> None:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="pam_rigs bag repair")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in result.schemas.items()}
        channel_ids = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], dict(c.metadata))
            for cid, c in result.channels.items()
        }
        for record in result.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        if not was_repaired:  # so that a later repair or info still says so
            writer.add_metadata("pam_rigs.repair", {"repaired": "true", "detail": result.detail})
        for message in messages:
            writer.add_message(
                channel_ids[message.channel_id], message.log_time, message.data, message.publish_time, message.sequence
            )
        writer.finish()

    return write


def _verify_rebuilt(aside: Path, counts: dict[str, int], name: str) -> None:
    """The rebuilt file reads back complete with every topic's count; else it is removed (BagError)."""
    check = scan(aside)
    rebuilt = {check.channels[cid].topic: n for cid, n in check.counts.items()}
    if not check.complete or any(rebuilt.get(topic, 0) != n for topic, n in counts.items()):
        aside.unlink()
        raise BagError(f"the rebuilt file did not verify ({check.status} {check.detail}); {name} is untouched")


def _replace_metadata(bag: Path, mcap_name: str, start: int, end: int, topics: list, custom: dict) -> None:
    """metadata.yaml written aside, then renamed over the old one (if any)."""
    aside = bag / "metadata.yaml.repairing"
    with contextlib.suppress(FileNotFoundError):  # never write through a stale or planted symlink
        aside.unlink()
    try:
        write_metadata(bag, [mcap_name], start, end, topics, custom, file_name=aside.name)
        with aside.open("rb") as stream:
            os.fsync(stream.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            aside.unlink()
        raise
    aside.replace(bag / "metadata.yaml")


def stated_counts(bag: Path, result: Scan, name: str) -> tuple[dict[str, int], dict[str, typing.Any]]:
    """metadata.yaml's message counts and run context, checked against the scanned MCAP.

    BagError (one line, "damaged") for a metadata.yaml that is not a regular file, that rosbags
    cannot read (wrong structure, missing keys) or whose counts disagree with the MCAP.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from pam_tools.bags.bag import bag_context, iter_counts

    metadata = bag / "metadata.yaml"
    try:
        if not stat.S_ISREG(metadata.stat().st_mode):
            raise ValueError("not a regular file")
        stated = dict(iter_counts(bag))
        if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in stated.values()):
            raise ValueError("a message_count is not a count")
        context = bag_context(bag)
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)):
            pass  # rosbags' own reading of metadata.yaml, as pam-analyze and pam-replay will do it
    except Exception as err:  # any shape of broken metadata.yaml: one line, never a traceback
        detail = " ".join(f"{type(err).__name__}: {err}".split())[:200]
        raise BagError(f"{bag}: metadata.yaml is damaged ({detail}); `pam-bag repair {bag}` rewrites it") from None
    found = {result.channels[cid].topic: n for cid, n in result.counts.items()}
    wrong = sorted(t for t in set(stated) | set(found) if stated.get(t, 0) != found.get(t, 0))
    if wrong:
        raise BagError(
            f"{bag}: damaged: metadata.yaml says {stated.get(wrong[0], 0)} messages on {wrong[0]}, "
            f"{name} holds {found.get(wrong[0], 0)}"
        )
    return stated, context


def verify_bag(bag: Path) -> None:
    """Refuse (BagError, one line) a bag that is not a directory of complete MCAP files + metadata.yaml.

    For the tools that read a bag (analyze, replay, openloop): a truncated or damaged file
    is named, with what to do, instead of a reader's traceback or a silently short run.
    """
    if not bag.is_dir():
        raise BagError(f"{bag} is not a bag directory")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag}: no .mcap file")
    results = []
    for path in files:
        result = scan(path)
        if not result.complete:
            hint = f"`pam-bag repair {bag}` first" if result.status == "truncated" else "it cannot be read"
            raise BagError(f"{bag}: {path.name} is {result.status} ({result.detail}); {hint}")
        results.append(result)
    if not (bag / "metadata.yaml").exists():
        raise BagError(f"{bag}: no metadata.yaml; `pam-bag repair {bag}` writes it")
    if len(files) == 1:  # the recorder writes one file; counts are per bag, so compared for one file only
        stated_counts(bag, results[0], files[0].name)


def info(bag: Path) -> tuple[str, bool]:
    """What `pam-bag info` prints, and whether the bag verified (counts only for a verified bag)."""
    path = _mcap_file(bag)
    result = scan(path)
    lines = [f"bag: {bag}"]
    messages = sum(result.counts.values())
    if not result.complete:
        action = (
            f"`pam-bag repair {bag}` keeps what is readable"
            if result.status == "truncated"
            else "its counts cannot be trusted"
        )
        lines.append(f"  {result.status}: {path.name}: {result.detail}, after {messages} readable messages; {action}")
        return "\n".join(lines), False
    if not (bag / "metadata.yaml").exists():
        lines.append(
            f"  no metadata.yaml beside the complete {path.name} ({messages} messages): "
            f"`pam-bag repair {bag}` writes it"
        )
        return "\n".join(lines), False
    try:
        stated, context = stated_counts(bag, result, path.name)
    except BagError as err:
        lines.append(f"  {str(err).removeprefix(f'{bag}: ')}")
        return "\n".join(lines), False
    lines.append(f"  verified: {path.name} complete, CRCs match, {messages} messages")
    for topic, count in stated.items():
        lines.append(f"  {topic}: {count}")
    for key in ("controller", "scenario", "rig_file", "git_describe", "wall_start_time", "repaired"):
        if key in context:
            lines.append(f"  {key}: {context[key]}")
    return "\n".join(lines), True


def build_parser() -> argparse.ArgumentParser:
    """pam-bag's command line (the docs' reference lists it from here)."""
    parser = OneLineParser(prog="pam-bag", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, what in (
        ("info", "verify the MCAP, then its topics and run context"),
        ("repair", "rebuild a killed recorder's bag so it opens"),
    ):
        sub.add_parser(name, help=what).add_argument("bag", type=Path, help="a rosbag2/MCAP directory")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "repair":
            counts = repair(args.bag)
            print(f"repaired {args.bag}: {sum(counts.values())} messages kept")
        text, verified = info(args.bag)
        print(text)
        code = 0 if verified else 1
    except BagError as err:
        print(f"pam-bag: error: {err}", file=sys.stderr)
        code = 2
    except StorageError as err:
        print(f"pam-bag: error: {err}", file=sys.stderr)
        code = 1
    except (OSError, ValueError, yaml.YAMLError) as err:  # a full disk: one line, the input untouched
        detail = f"{err.strerror}: {err.filename}" if isinstance(err, OSError) and err.strerror else str(err)
        print(f"pam-bag: error: {detail}", file=sys.stderr)
        code = 2 if isinstance(err, FileNotFoundError) else 1
    raise SystemExit(code)


if __name__ == "__main__":
    main()
