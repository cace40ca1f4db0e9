"""A small rosbag2 (storage ``mcap``) writer and reader layer. No rclpy.

Bag folder ``<dir>/`` with one file ``<dir name>_0.mcap`` and ``metadata.yaml``, laid out as
rosbag2 (Jazzy, metadata version 9) writes it:

- MCAP header profile ``ros2``; one schema per message type, encoding ``ros2msg``, data the
  complete ``.msg`` definition with its dependencies in rosbag2's form (top-level text, then
  for every dependency a line of 80 ``=`` and ``MSG: <pkg>/<Type>``, depth first, each type
  once; the same algorithm as rosbag2_cpp's LocalMessageDefinitionSource), generated from the
  installed ``share/<pkg>/msg/*.msg`` files found through the ament index.
- one channel per topic, message encoding ``cdr``, channel metadata
  ``offered_qos_profiles`` (YAML list in rosbag2's v9 form: enum names as lower-case strings,
  durations as ``{sec, nsec}``) and ``topic_type_hash`` (RIHS01 hash from the installed
  ``share/<pkg>/msg/<Type>.json``).
- chunked, uncompressed by default (CPU is the recorder's bottleneck; zstd/lz4 selectable),
  written through an unbuffered file: a chunk is on disk as soon as it is complete, so a
  killed writer loses at most the chunk in progress (the file then has no summary/footer;
  ``mcap``'s stream reader still reads every complete chunk).
- MCAP metadata records: the caller's (``add_metadata``, written at once, so they survive a
  kill) and, on ``close()``, ``rosbag2`` / ``serialized_metadata`` (as rosbag2 does).
- ``metadata.yaml`` written on ``close()`` (atomically: temp file + rename).

A bag folder that exists already is never overwritten: ``BagWriter`` raises FileExistsError.
"""
from __future__ import annotations

import json
import os
import re
import struct
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

ROSBAG2_VERSION = 9
DELIMITER = "=" * 80 + "\n"
PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                             "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
# rosbag2's field-type pattern for .msg text ("foo_msgs/Bar" in "foo_msgs/Bar[] bar").
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


# --- message definitions from the ament index ----------------------------------------------
def share_dir(package: str) -> Path:
    """``share/<package>`` of an installed ROS package.

    Looked up through the ament index (AMENT_PREFIX_PATH); the ROS wheels installed from PyPI
    put their index into the Python prefix (``sys.prefix``), which is searched too when it is
    not on AMENT_PREFIX_PATH. Raises LookupError when the package is not installed."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError:
        pass
    for prefix in (sys.prefix, sys.base_prefix):
        if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).exists():
            return Path(prefix) / "share" / package
    raise LookupError(f"ROS package {package!r} not found in the ament index (AMENT_PREFIX_PATH) "
                      f"nor in {sys.prefix}")


def _split_type(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"not a ROS type name: {type_name!r} (expected pkg/msg/Type or pkg/Type)")


@cache
def _msg_text(type_name: str) -> str:
    pkg, ns, name = _split_type(type_name)
    path = share_dir(pkg) / ns / f"{name}.msg"
    if not path.is_file():
        raise LookupError(f"no .msg definition for {type_name!r} at {path}")
    return path.read_text()


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)  # std::set order, as rosbag2


@cache
def message_definition(type_name: str) -> str:
    """Complete ``ros2msg`` definition of ``type_name`` (e.g. ``sensor_msgs/msg/JointState``)."""
    seen: set[str] = set()

    def append(t: str, depth: int) -> str:
        if depth <= 0:
            raise RuntimeError(f"recursion too deep resolving {type_name!r}")
        text = _msg_text(t)
        out = text
        for dep in _msg_dependencies(text, _split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + "MSG: " + dep + "\n" + append(dep, depth - 1)
        return out

    return append(type_name, 50)


@cache
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of ``type_name`` from the installed type description (``.json``); '' if absent."""
    pkg, ns, name = _split_type(type_name)
    path = share_dir(pkg) / ns / f"{name}.json"
    try:
        hashes = json.loads(path.read_text())["type_hashes"]
    except (OSError, KeyError, ValueError):
        return ""
    full = f"{pkg}/{ns}/{name}"
    return next((h["hash_string"] for h in hashes if h.get("type_name") == full), "")


# --- QoS in rosbag2's form -------------------------------------------------------------------
def _duration(d: Any) -> dict[str, int]:
    ns = int(getattr(d, "nanoseconds", d))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy(p: Any) -> str:
    return p.name.lower() if hasattr(p, "name") else str(p).lower()


def qos_dict(qos: Any) -> dict[str, Any]:
    """One QoS profile (an rclpy QoSProfile or anything with its attributes) in rosbag2 v9 form."""
    return {
        "history": _policy(qos.history),
        "depth": int(qos.depth),
        "reliability": _policy(qos.reliability),
        "durability": _policy(qos.durability),
        "deadline": _duration(qos.deadline),
        "lifespan": _duration(qos.lifespan),
        "liveliness": _policy(qos.liveliness),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Profiles as the YAML string rosbag2 stores in the MCAP channel metadata."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False).strip()


# --- writer ----------------------------------------------------------------------------------
class _DirectFile:
    """Unbuffered, exclusive-create file for the MCAP writer: every record batch the writer
    emits goes straight to the OS (no user-space buffer to lose on SIGKILL). Deliberately not
    an io.RawIOBase, which mcap's Writer would wrap in a BufferedWriter."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "xb", buffering=0)  # noqa: SIM115 - closed in close()
        self.bytes_written = 0

    def write(self, data: bytes) -> int:
        mv = memoryview(data)
        while mv:
            n = self._f.write(mv)
            mv = mv[n:]
        self.bytes_written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass  # nothing buffered

    def close(self) -> None:
        self._f.close()


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos_profiles: list[dict[str, Any]]
    type_hash: str


@dataclass
class BagWriter:
    """rosbag2 MCAP bag folder writer (see the module docstring).

    ``path``: the bag folder to create (its parent is created if needed; the folder itself
    must not exist). ``chunk_size``: uncompressed bytes per MCAP chunk.
    Usage: ``add_topic`` for every topic, ``write`` messages, ``close``.
    """

    path: Path
    chunk_size: int = 256 * 1024
    compression: str = "none"
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = "jazzy"
    library: str = "drillarm"

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {self.compression!r}")
        if self.chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {self.chunk_size}")
        for k, v in self.custom_data.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise ValueError(f"custom_data must map str to str, got {k!r}: {v!r}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.path.mkdir()  # atomic: exactly one writer gets a given folder
        except FileExistsError:
            raise FileExistsError(
                f"bag folder {self.path} exists already; refusing to overwrite it "
                "(choose another name or out_dir)") from None
        self.file_name = f"{self.path.name}_0.mcap"
        self._file = _DirectFile(self.path / self.file_name)
        self._writer = Writer(self._file, chunk_size=self.chunk_size,
                              compression=_COMPRESSION[self.compression])
        self._writer.start(profile="ros2", library=self.library)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._counts: dict[int, int] = {}
        self._t_min = 2**63 - 1
        self._t_max = -1
        self.closed = False

    # The hot path of the recorder calls this bound method once per message: keep it lean.
    def write(self, channel_id: int, log_time_ns: int, publish_time_ns: int, data: bytes,
              sequence: int = 0) -> None:
        """Append one serialized (CDR) message to the channel ``channel_id`` (from add_topic)."""
        self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence)
        self._counts[channel_id] += 1
        if log_time_ns < self._t_min:
            self._t_min = log_time_ns
        if log_time_ns > self._t_max:
            self._t_max = log_time_ns

    def add_topic(self, topic: str, type_name: str, qos_profiles: Sequence[Any] = (),
                  definition: str | None = None, topic_type_hash: str | None = None) -> int:
        """Register a topic; returns its channel id. The schema is ``definition`` (``ros2msg``
        text) when given (a bag copied from another, e.g. ``repair``), else generated from the
        installed .msg files; likewise the type hash."""
        if self.closed:
            raise ValueError("bag is closed")
        if topic in self._topics:
            raise ValueError(f"topic {topic!r} added twice")
        if type_name not in self._schemas:
            text = message_definition(type_name) if definition is None else definition
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=text.encode())
        profiles = [p if isinstance(p, Mapping) else qos_dict(p) for p in qos_profiles]
        h = type_hash(type_name) if topic_type_hash is None else topic_type_hash
        meta = {"offered_qos_profiles": qos_yaml(profiles)}
        if h:
            meta["topic_type_hash"] = h
        cid = self._writer.register_channel(topic=topic, message_encoding="cdr",
                                            schema_id=self._schemas[type_name], metadata=meta)
        self._topics[topic] = _Topic(topic, type_name, cid, profiles, h)
        self._counts[cid] = 0
        return cid

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """MCAP metadata record, written to disk at once (survives a killed writer)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._writer.flush()

    def flush(self) -> None:
        """Close the chunk in progress and put it on disk."""
        if not self.closed:
            self._writer.flush()

    @property
    def bytes_written(self) -> int:
        return self._file.bytes_written

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def topic_counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return {t.name: self._counts[t.channel_id] for t in self._topics.values()}

    def metadata(self) -> dict[str, Any]:
        """``rosbag2_bagfile_information`` (v9) of what has been written so far."""
        n = self.message_count
        start = self._t_min if n else 0
        duration = self._t_max - self._t_min if n else 0
        stamp = {"nanoseconds_since_epoch": int(start)}
        dur = {"nanoseconds": int(duration)}
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": dur,
            "starting_time": stamp,
            "message_count": n,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos_profiles,
                                    "type_description_hash": t.type_hash},
                 "message_count": self._counts[t.channel_id]}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": dict(stamp), "duration": dict(dur),
                       "message_count": n}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    def close(self) -> dict[str, Any]:
        """Finish the MCAP file (summary, footer) and write metadata.yaml. Returns the metadata."""
        if self.closed:
            return self.metadata()
        info = self.metadata()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)})
        self._writer.finish()
        self._file.close()
        write_metadata_yaml(self.path, info)
        self.closed = True
        return info


def write_metadata_yaml(bag_dir: Path, info: Mapping[str, Any]) -> None:
    """``metadata.yaml`` with ``rosbag2_bagfile_information: info`` (temp file + rename)."""
    text = yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, sort_keys=False,
                          default_flow_style=False)
    tmp = Path(bag_dir) / "metadata.yaml.tmp"
    tmp.write_text(text)
    os.replace(tmp, Path(bag_dir) / "metadata.yaml")


# --- reader ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RawMessage:
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def mcap_files(bag_dir: Path) -> list[Path]:
    """The bag's MCAP files: from metadata.yaml when present, else every ``*.mcap`` (sorted)."""
    bag_dir = Path(bag_dir)
    meta = bag_dir / "metadata.yaml"
    if meta.is_file():
        info = read_metadata(bag_dir)
        return [bag_dir / Path(p).name for p in info["relative_file_paths"]]
    files = sorted(bag_dir.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{bag_dir}: no metadata.yaml and no .mcap file; not a bag folder")
    return files


def read_metadata(bag_dir: Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of ``bag_dir/metadata.yaml``."""
    path = Path(bag_dir) / "metadata.yaml"
    try:
        return yaml.safe_load(path.read_text())["rosbag2_bagfile_information"]
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a rosbag2 metadata file ({exc})") from None


MCAP_MAGIC = b"\x89MCAP0\r\n"
TRUNCATED = (EndOfFile, struct.error)
"""What mcap's StreamReader raises at a record cut off by a killed writer."""


def is_finished(path: Path) -> bool:
    """True when the MCAP file ends with its footer magic (summary written by close())."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(MCAP_MAGIC):
            return False
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return f.read() == MCAP_MAGIC


def mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    """MCAP metadata records (name -> key/value dict) of one file, finished or not."""
    with open(path, "rb") as f:
        if is_finished(path):
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        out: dict[str, dict[str, str]] = {}
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if type(rec).__name__ == "Metadata":
                    out[rec.name] = dict(rec.metadata)
        except TRUNCATED:  # the tail of a killed writer's file
            pass
        return out


def read_schemas(path: Path) -> dict[str, tuple[str, str]]:
    """Schemas of one MCAP file (finished or not): type name -> (encoding, definition text)."""
    out: dict[str, tuple[str, str]] = {}
    with open(path, "rb") as f:
        if is_finished(path):
            summary = make_reader(f).get_summary()
            if summary is not None and summary.schemas:
                return {s.name: (s.encoding, s.data.decode()) for s in summary.schemas.values()}
            f.seek(0)
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if type(rec).__name__ == "Schema":
                    out[rec.name] = (rec.encoding, rec.data.decode())
        except TRUNCATED:  # the tail of a killed writer's file
            pass
    return out


def iter_raw(bag_dir: Path, topics: Sequence[str] | None = None,
             log_time_order: bool = True) -> Iterator[RawMessage]:
    """Every message of the bag. Finished files: through the summary index, in log-time order
    (or, cheaper, in file order with ``log_time_order=False``); a file without summary (killed
    writer) is streamed in file order up to its last complete record (iter_raw_unfinished)."""
    for path in mcap_files(bag_dir):
        if not is_finished(path):
            yield from iter_raw_unfinished(path, topics)
            continue
        with open(path, "rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(topics=topics,
                                                                      log_time_order=log_time_order):
                yield RawMessage(channel.topic, schema.name if schema else "", msg.log_time,
                                 msg.publish_time, msg.data)


def iter_raw_unfinished(path: Path, topics: Sequence[str] | None = None) -> Iterator[RawMessage]:
    """Messages of an MCAP file that may lack its summary/footer (a killed writer), in file
    order, up to the last complete record (mcap's StreamReader; a truncated record ends it)."""
    want = set(topics) if topics is not None else None
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        try:
            for rec in reader.records:
                kind = type(rec).__name__
                if kind == "Schema":
                    schemas[rec.id] = rec.name
                elif kind == "Channel":
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                elif kind == "Message":
                    topic, tname = channels[rec.channel_id]
                    if want is None or topic in want:
                        yield RawMessage(topic, tname, rec.log_time, rec.publish_time, rec.data)
        except TRUNCATED:  # a truncated last record ends the readable part
            return
