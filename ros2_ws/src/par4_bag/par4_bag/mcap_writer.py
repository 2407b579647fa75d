"""A rosbag2-compatible bag writer: one chunked, compressed MCAP file plus ``metadata.yaml`` (no rclpy).

What ``ros2 bag`` (Jazzy, storage ``mcap``), rosbags and Foxglove expect, and what this writes:

- header profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, data
  the full definition text (:mod:`par4_bag.msgdefs`); one channel per topic, message encoding
  ``cdr``, metadata ``offered_qos_profiles`` (a YAML string, rosbag2 version-9 layout: policy
  names, durations as ``{sec, nsec}``) and ``topic_type_hash`` (RIHS01);
- messages with ``log_time`` = receive time and ``publish_time`` = source time [ns since epoch];
- on :meth:`BagWriter.close`, a metadata record ``rosbag2`` whose only key ``serialized_metadata``
  is the bag metadata (version 9), then the summary (schemas, channels, statistics, chunk and
  metadata indexes) and ``metadata.yaml`` beside the file.

The bag metadata is laid out as rosbag2 Jazzy's ``YAML::convert<BagMetadata>::encode``
(``rosbag2_storage/include/rosbag2_storage/yaml.hpp``, ``src/rosbag2_storage/qos.cpp``): at
version 9 each topic's ``offered_qos_profiles`` is a YAML *sequence* of QoS maps (only the channel
metadata keeps the string), an empty ``custom_data`` is null. rosbag2 decodes version 9 that way
and refuses a string there (the layout of version 8 and earlier, which par4 wrote before):
:func:`legacy_qos_layout` spots such a bag, ``par4 bag recover`` rewrites it.

The bag folder layout is rosbag2's: ``<bag>/metadata.yaml`` and ``<bag>/<bag name>_0.mcap``.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from par4_bag.msgdefs import MessageDefinition

BAG_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = "par4_bag"
COMPRESSIONS = ("zstd", "lz4", "none")
MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE: {sec: 9223372036, nsec: 854775807}
START_METADATA = "par4_custom_data"  # metadata record written at the start (recover reads it back)


class BagWriteError(RuntimeError):
    """The bag cannot be created or written (folder exists, bad option, disk error)."""


@dataclass
class TopicRecord:
    """A topic of the bag being written, with the counts :meth:`BagWriter.write` keeps."""

    name: str
    type_name: str
    channel_id: int
    qos_yaml: str
    type_hash: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class BagStats:
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    topics: dict[str, TopicRecord] = field(default_factory=dict)


def _compressor(compression: str, level: int) -> Any:
    """bytes -> compressed bytes for a chunk (the codecs release the GIL while they work)."""
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=level).compress
    if compression == "lz4":
        import lz4.frame

        return lambda data: lz4.frame.compress(data, compression_level=max(0, level))
    return lambda data: data


class McapFile:
    """A chunked MCAP writer (MCAP spec v0): schema and channel records in the data section as
    they are registered, messages in compressed chunks each followed by its message indexes, and
    on :meth:`finish` the summary (schemas, channels, statistics, chunk and metadata indexes,
    summary offsets), the footer and the closing magic.

    The message records of a chunk are packed with one ``struct`` call each and compressed in one
    call, so the chunk's cost is mostly the codec's (which does not hold the GIL).
    """

    def __init__(self, stream: IO[bytes], compression: str = "zstd", level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(f"compression must be one of {list(COMPRESSIONS)}, not {compression!r}")
        self._out = stream
        self._pos = 0
        self._compression = "" if compression == "none" else compression
        self._compress = _compressor(compression, level)
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._n = 0
        self._start = self._end = 0
        self._reset_chunk()

    # --- data section -------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._pos += len(data)

    def _record(self, record: Any) -> int:
        """Write one non-chunk record; return its offset."""
        b = RecordBuilder()
        record.write(b)
        offset = self._pos
        self._write(b.end())
        return offset

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC)
        self._record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels.append(channel)
        self._record(channel)
        return channel.id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.flush_chunk()
        b = RecordBuilder()
        Metadata(name=name, metadata=dict(data)).write(b)
        raw = b.end()
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(raw), name=name))
        self._write(raw)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        head = _MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
        self._index.setdefault(channel_id, []).append((log_time, self._chunk_bytes))
        self._parts.append(head)
        self._parts.append(data)
        self._chunk_bytes += len(head) + len(data)
        if self._chunk_start is None or log_time < self._chunk_start:
            self._chunk_start = log_time
        if self._chunk_end is None or log_time > self._chunk_end:
            self._chunk_end = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        if self._n == 0 or log_time < self._start:
            self._start = log_time
        self._end = max(self._end, log_time)
        self._n += 1
        if self._chunk_bytes >= self._chunk_size:
            self.flush_chunk()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_bytes = 0
        self._chunk_start: int | None = None
        self._chunk_end: int | None = None

    def flush_chunk(self) -> None:
        """Write the chunk in progress (if any) and its message indexes."""
        if not self._parts:
            return
        raw = b"".join(self._parts)
        packed = self._compress(raw)
        comp = self._compression.encode()
        body = struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(raw), zlib.crc32(raw))
        body += struct.pack("<I", len(comp)) + comp + struct.pack("<Q", len(packed))
        chunk_offset = self._pos
        self._write(struct.pack("<BQ", Opcode.CHUNK, len(body) + len(packed)) + body)
        self._write(packed)
        chunk_length = self._pos - chunk_offset
        index_offsets: dict[int, int] = {}
        b = RecordBuilder()
        index_start = self._pos
        for cid, entries in self._index.items():
            index_offsets[cid] = index_start + b.count
            MessageIndex(channel_id=cid, records=entries).write(b)
        index = b.end()
        self._write(index)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets, message_index_length=len(index),
            compression=self._compression, compressed_size=len(packed), uncompressed_size=len(raw)))
        self._reset_chunk()

    def flush(self) -> None:
        """The chunk in progress to the file, and the file's buffer to the OS."""
        self.flush_chunk()
        self._out.flush()

    # --- summary ------------------------------------------------------------------------------
    def finish(self) -> None:
        self.flush_chunk()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self._pos
        b = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[Any]) -> None:
            if not records:
                return
            start = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=b.count - start))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._n, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start if self._n else 0, message_end_time=self._end if self._n else 0,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._write(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc))
        self._write(MAGIC)
        self._out.flush()


def duration_dict(ns: int) -> dict[str, int]:
    """ns -> rosbag2 ``{sec, nsec}``; infinite stays ``{9223372036, 854775807}``."""
    ns = max(0, min(int(ns), INFINITE_NS))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Offered QoS profiles -> the channel's ``offered_qos_profiles`` string (rosbag2's
    ``serialize_rclcpp_qos_vector`` at version 9: the YAML dump of :func:`qos_maps`).

    Each profile: history, depth, reliability, durability, liveliness (policy names such as
    ``keep_last``, ``reliable``, ``volatile``, ``automatic``), deadline, lifespan,
    liveliness_lease_duration [ns], avoid_ros_namespace_conventions. '' for no profile.
    """
    if not profiles:
        return ""
    return yaml.safe_dump(qos_maps(profiles), sort_keys=False, default_flow_style=False)


def qos_list(channel_qos: str) -> list[dict[str, Any]]:
    """A channel's ``offered_qos_profiles`` string -> the version-9 sequence for the bag metadata."""
    if not channel_qos.strip():
        return []
    doc = yaml.safe_load(channel_qos)
    if not isinstance(doc, list) or not all(isinstance(p, dict) for p in doc):
        raise BagWriteError(f"offered_qos_profiles is not a sequence of QoS maps: {channel_qos[:80]!r}")
    return doc


def legacy_qos_layout(info: Mapping[str, Any]) -> bool:
    """True for a version-9 bag metadata mapping with an ``offered_qos_profiles`` string (rosbag2
    refuses it; par4 wrote that before)."""
    if int(info.get("version", 0) or 0) < 9:
        return False
    for t in info.get("topics_with_message_count") or []:
        if isinstance((t.get("topic_metadata") or {}).get("offered_qos_profiles"), str):
            return True
    return False


def qos_maps(profiles: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Offered QoS profiles -> rosbag2's version-9 QoS maps (``convert<rclcpp::QoS>::encode``)."""
    out = []
    for p in profiles:
        out.append(
            {
                "history": str(p.get("history", "unknown")),
                "depth": int(p.get("depth", 0)),
                "reliability": str(p.get("reliability", "reliable")),
                "durability": str(p.get("durability", "volatile")),
                "deadline": duration_dict(p.get("deadline", INFINITE_NS)),
                "lifespan": duration_dict(p.get("lifespan", INFINITE_NS)),
                "liveliness": str(p.get("liveliness", "automatic")),
                "liveliness_lease_duration": duration_dict(p.get("liveliness_lease_duration", INFINITE_NS)),
                "avoid_ros_namespace_conventions": bool(p.get("avoid_ros_namespace_conventions", False)),
            }
        )
    return out


def bag_metadata(
    file_name: str,
    stats: BagStats,
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = ROS_DISTRO,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (version 9) of a one-file MCAP bag."""
    start = stats.start_ns or 0
    duration = (stats.end_ns - start) if stats.end_ns is not None and stats.start_ns is not None else 0
    topics = [
        {
            "topic_metadata": {
                "name": t.name,
                "type": t.type_name,
                "serialization_format": "cdr",
                "offered_qos_profiles": qos_list(t.qos_yaml),
                "type_description_hash": t.type_hash,
            },
            "message_count": t.count,
        }
        for t in sorted(stats.topics.values(), key=lambda t: t.channel_id)
    ]
    return {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": stats.message_count,
        "topics_with_message_count": topics,
        "compression_format": "",  # chunk compression is inside the MCAP file (storage level)
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": int(start)},
                "duration": {"nanoseconds": int(duration)},
                "message_count": stats.message_count,
            }
        ],
        # rosbag2 encodes an empty map as a null node
        "custom_data": {str(k): str(v) for k, v in custom_data.items()} if custom_data else None,
        "ros_distro": ros_distro,
    }


def write_metadata_yaml(bag_dir: Path, info: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` (via a temporary file, so a reader never sees half of it)."""
    path = bag_dir / "metadata.yaml"
    tmp = bag_dir / ".metadata.yaml.tmp"
    tmp.write_text(
        yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, sort_keys=False, default_flow_style=False),
        encoding="utf-8",
    )
    tmp.replace(path)
    return path


def mcap_file_name(bag_dir: Path) -> str:
    """rosbag2's name for the first (only) file of a bag folder."""
    return f"{bag_dir.name}_0.mcap"


class BagWriter:
    """Write one bag folder. Not thread-safe: one thread calls add_topic/write/flush/close.

    compression: 'zstd', 'lz4' or 'none' (per chunk), at ``compression_level`` (zstd: 1 is about
    3.5 times faster than the codec's default 3 on camera images, for a slightly larger file);
    chunk_size: uncompressed bytes per chunk.
    """

    def __init__(
        self,
        bag_dir: str | Path,
        compression: str = "zstd",
        chunk_size: int = 4 * 1024 * 1024,
        custom_data: Mapping[str, str] | None = None,
        overwrite: bool = False,
        compression_level: int = 1,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(f"compression must be one of {list(COMPRESSIONS)}, not {compression!r}")
        if chunk_size < 1024:
            raise BagWriteError(f"chunk_size must be at least 1024 bytes, not {chunk_size}")
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and any(self.bag_dir.iterdir()) and not overwrite:
            raise BagWriteError(f"bag folder {self.bag_dir} exists and is not empty")
        try:
            self.bag_dir.mkdir(parents=True, exist_ok=True)
            self.path = self.bag_dir / mcap_file_name(self.bag_dir)
            self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagWriteError(f"cannot create {self.bag_dir}: {exc}") from None
        self.compression = compression
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._writer = McapFile(self._stream, compression, compression_level, chunk_size)
        self._writer.start(profile="ros2", library=LIBRARY)
        if self.custom_data:  # known at the start: kept even if the recording is killed
            self._writer.add_metadata(START_METADATA, dict(self.custom_data))
        self._stream.flush()
        self._schemas: dict[str, int] = {}
        self.stats = BagStats()
        self.closed = False

    def add_topic(
        self,
        name: str,
        definition: MessageDefinition,
        qos_profiles: Sequence[Mapping[str, Any]] = (),
    ) -> int:
        """Register a topic (once) with its type's schema; return its channel id."""
        qos = qos_yaml(qos_profiles)
        meta = {"offered_qos_profiles": qos, "topic_type_hash": definition.type_hash}
        return self.add_channel(name, definition.type_name, definition.encoding, definition.text.encode("utf-8"), meta)

    def add_channel(
        self, name: str, type_name: str, schema_encoding: str, schema_data: bytes, metadata: Mapping[str, str]
    ) -> int:
        """Register a topic from raw schema and channel-metadata fields (used by recovery)."""
        if name in self.stats.topics:
            return self.stats.topics[name].channel_id
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name=type_name, encoding=schema_encoding, data=schema_data)
            self._schemas[type_name] = schema_id
        meta = {str(k): str(v) for k, v in metadata.items()}
        channel_id = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=schema_id, metadata=meta
        )
        self.stats.topics[name] = TopicRecord(
            name, type_name, channel_id, meta.get("offered_qos_profiles", ""), meta.get("topic_type_hash", "")
        )
        return channel_id

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message of a registered topic; times in ns since epoch."""
        rec = self.stats.topics[topic]
        self._writer.add_message(
            channel_id=rec.channel_id,
            log_time=log_time,
            data=data,
            publish_time=log_time if publish_time is None else publish_time,
            sequence=sequence & 0xFFFFFFFF,
        )
        rec.count += 1
        rec.first_ns = log_time if rec.first_ns is None else min(rec.first_ns, log_time)
        rec.last_ns = log_time if rec.last_ns is None else max(rec.last_ns, log_time)
        s = self.stats
        s.message_count += 1
        s.start_ns = log_time if s.start_ns is None else min(s.start_ns, log_time)
        s.end_ns = log_time if s.end_ns is None else max(s.end_ns, log_time)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (survives a SIGKILL)."""
        self._writer.flush()

    def metadata(self) -> dict[str, Any]:
        return bag_metadata(self.path.name, self.stats, self.custom_data)

    def close(self, custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
        """Finish the file (metadata record, summary, footer) and write ``metadata.yaml``."""
        if self.closed:
            return self.metadata()
        self.custom_data.update({str(k): str(v) for k, v in (custom_data or {}).items()})
        info = self.metadata()
        self._writer.flush()  # the last chunk first, then the metadata record, then the summary
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False, default_flow_style=False)}
        )
        self._writer.finish()
        self._stream.close()
        write_metadata_yaml(self.bag_dir, info)
        self.closed = True
        return info


def custom_json(value: Any) -> str:
    """Custom data values are strings: structured values are stored as compact JSON."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"), sort_keys=True)
