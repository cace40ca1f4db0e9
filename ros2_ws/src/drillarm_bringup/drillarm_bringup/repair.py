"""repair: a finalised copy of a bag whose recorder was killed (SPEC 8).

    ros2 run drillarm_bringup repair BAG [--out DIR]

A recorder killed with SIGKILL (or a power cut) leaves an MCAP file without summary, chunk
indexes, statistics and footer, and no ``metadata.yaml``: streaming readers recover its
complete chunks, but an indexed reader (``mcap``'s ``make_reader`` on a seekable file,
``@mcap/core``'s McapIndexedReader as Foxglove uses it, ``rosbags``' reader) needs the summary
and refuses the file. ``repair`` reads the file with ``mcap``'s own streaming reader
(``StreamReader``, the non-seeking reader; it stops at the first record cut off by the kill)
and writes every message it recovers, in file order, with the same schemas, channels
(topic, QoS, type hash), log / publish times, sequence numbers and metadata records, into a
new bag folder through ``mcap``'s ``Writer`` (``bag.BagWriter``): summary, chunk indexes,
statistics, footer, and a ``metadata.yaml`` whose counts are the messages written. The run
description of the ``drillarm`` metadata record (scenario, controller, mode, ...) becomes the
``custom_data``, with ``repaired_from`` = the original file's name.

The original is never written to: it is opened read-only, and the output folder (``--out``,
default ``<BAG>_repaired`` beside it) must not exist (exit 2 otherwise). What a killed
recorder had not yet put on disk (the chunk in progress, at most ``flush_period_s`` of data)
is not in the file and cannot be recovered by any tool.

Exit codes: 0 repaired (or nothing to repair: the bag is finalised already), 2 bad input.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from . import bag as baglib

RUN_RECORD = "drillarm"
"""Name of the MCAP metadata record with the run description (recorder_node)."""
REBUILT_RECORDS = ("rosbag2",)
"""Metadata records BagWriter.close() writes anew from the repaired counts (not copied)."""


@dataclass
class RepairResult:
    """What ``repair_bag`` read and wrote."""

    source: Path
    out_dir: Path
    messages: int = 0
    """Messages recovered from the source and written to the repaired bag."""
    topic_counts: dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    """True when the source ended inside a record (the part of it on disk is dropped)."""
    source_bytes: int = 0

    def summary(self) -> str:
        tail = ("; the source ended inside a record (cut off by the kill), which is dropped" if self.truncated
                else "; the source ended after its last complete record")
        return (f"repaired {self.source} -> {self.out_dir}: {self.messages} messages on "
                f"{len(self.topic_counts)} topics{tail}")


def source_file(bag: Path) -> Path:
    """The one MCAP file of ``bag`` (a bag folder or an ``.mcap`` file)."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    if not bag.is_dir():
        raise FileNotFoundError(f"{bag}: no such bag folder or MCAP file")
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise ValueError(f"{bag}: expected one .mcap file, found {len(files)} ({[p.name for p in files]})")
    return files[0]


def default_out(bag: Path) -> Path:
    """``<BAG>_repaired`` beside the bag folder (or beside the .mcap file's folder)."""
    bag = Path(bag).resolve()
    folder = bag.parent if bag.is_file() else bag
    return folder.with_name(folder.name + "_repaired")


def _qos_profiles(channel: Channel) -> list[dict]:
    text = channel.metadata.get("offered_qos_profiles", "")
    profiles = yaml.safe_load(text) if text else []
    return profiles if isinstance(profiles, list) else []


def repair_bag(bag: Path | str, out_dir: Path | str | None = None) -> RepairResult:
    """Write the finalised copy of ``bag`` into ``out_dir`` (a new folder; see the module
    docstring). FileExistsError when ``out_dir`` exists; ValueError when the source is not
    MCAP or holds nothing to recover."""
    src = source_file(Path(bag))
    out = Path(out_dir) if out_dir is not None else default_out(Path(bag))
    if out.resolve() == src.parent.resolve() or out.resolve() == src.resolve():
        raise FileExistsError(f"{out}: the output must be a new folder, not the original bag")
    with open(src, "rb") as f:
        if f.read(len(baglib.MCAP_MAGIC)) != baglib.MCAP_MAGIC:
            raise ValueError(f"{src}: not an MCAP file (no MCAP magic at its start)")
    res = RepairResult(source=src, out_dir=out, source_bytes=src.stat().st_size)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    out_channel: dict[int, int] = {}
    pending_meta: list[Metadata] = []
    writer: baglib.BagWriter | None = None

    def open_writer(custom: dict[str, str]) -> baglib.BagWriter:
        # BagWriter's default chunk size = the recorder's (the source's is not stored in the file)
        return baglib.BagWriter(out, custom_data={**custom, "repaired_from": src.name})

    with open(src, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    if rec.name not in REBUILT_RECORDS:
                        pending_meta.append(rec)
                elif isinstance(rec, Message):
                    if writer is None:  # the run record comes first (written at the recorder's start)
                        run = next((dict(m.metadata) for m in pending_meta if m.name == RUN_RECORD), {})
                        writer = open_writer(run)
                    if pending_meta:
                        for m in pending_meta:
                            writer.add_metadata(m.name, m.metadata)
                        pending_meta.clear()
                    cid = out_channel.get(rec.channel_id)
                    if cid is None:
                        ch = channels[rec.channel_id]
                        sc = schemas.get(ch.schema_id)
                        if sc is None or sc.encoding != "ros2msg":
                            raise ValueError(f"{src}: channel {ch.topic!r} has no ros2msg schema")
                        cid = writer.add_topic(ch.topic, sc.name, _qos_profiles(ch),
                                               definition=sc.data.decode(),
                                               topic_type_hash=ch.metadata.get("topic_type_hash", ""))
                        out_channel[rec.channel_id] = cid
                    writer.write(cid, rec.log_time, rec.publish_time, rec.data, rec.sequence)
        except baglib.TRUNCATED:
            res.truncated = True
    if writer is None:
        raise ValueError(f"{src}: no complete message to recover (nothing written)")
    for m in pending_meta:  # metadata records after the last message
        writer.add_metadata(m.name, m.metadata)
    # channels that were announced but never got a message: keep them (a topic with 0 messages)
    for old_id, ch in channels.items():
        sc = schemas.get(ch.schema_id)
        if old_id not in out_channel and sc is not None and sc.encoding == "ros2msg" \
                and ch.topic not in writer.topic_counts():
            writer.add_topic(ch.topic, sc.name, _qos_profiles(ch), definition=sc.data.decode(),
                             topic_type_hash=ch.metadata.get("topic_type_hash", ""))
    writer.close()
    res.messages = writer.message_count
    res.topic_counts = writer.topic_counts()
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="repair", description="Write a finalised copy (summary, indexes, "
                                 "metadata.yaml) of a bag whose recorder was killed. The original is not "
                                 "touched.")
    ap.add_argument("bag", type=Path, help="bag folder (or its .mcap file)")
    ap.add_argument("--out", type=Path, default=None,
                    help="new bag folder for the repaired copy (must not exist); default <BAG>_repaired")
    args = ap.parse_args(argv)
    try:
        src = source_file(args.bag)
        if baglib.is_finished(src):
            print(f"repair: {src} is finalised already (it has its summary and footer); nothing to repair")
            return 0
        res = repair_bag(args.bag, args.out)
    except (OSError, ValueError) as exc:
        print(f"repair: {exc}", file=sys.stderr)
        return 2
    print(res.summary())
    for t, n in res.topic_counts.items():
        print(f"  {t:40s} {n:8d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
