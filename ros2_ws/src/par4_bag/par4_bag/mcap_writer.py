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

The MCAP records are written by :mod:`par4_bag.mcap_file`, the rosbag2 metadata is made by
:mod:`par4_bag.bag_metadata` (the layout rosbag2 Jazzy decodes); both are imported from here too.

The bag folder layout is rosbag2's: ``<bag>/metadata.yaml`` and ``<bag>/<bag name>_0.mcap``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from par4_bag.bag_metadata import (
    BAG_VERSION,
    INFINITE_NS,
    ROS_DISTRO,
    BagStats,
    TopicRecord,
    bag_metadata,
    duration_dict,
    legacy_qos_layout,
    mcap_file_name,
    qos_list,
    qos_maps,
    qos_yaml,
    write_metadata_yaml,
)
from par4_bag.mcap_file import COMPRESSIONS, MAGIC, BagWriteError, McapFile
from par4_bag.msgdefs import MessageDefinition

__all__ = [
    "BAG_VERSION", "COMPRESSIONS", "INFINITE_NS", "LIBRARY", "MAGIC", "ROS_DISTRO", "START_METADATA", "BagStats",
    "BagWriteError", "BagWriter", "McapFile", "TopicRecord", "bag_metadata", "custom_json", "duration_dict",
    "legacy_qos_layout", "mcap_file_name", "qos_list", "qos_maps", "qos_yaml", "write_metadata_yaml",
]

LIBRARY = "par4_bag"
START_METADATA = "par4_custom_data"  # metadata record written at the start (recover reads it back)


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
        self.closed = False
        try:
            self._writer.start(profile="ros2", library=LIBRARY)
            if self.custom_data:  # known at the start: kept even if the recording is killed
                self._writer.add_metadata(START_METADATA, dict(self.custom_data))
            self._stream.flush()
        except OSError as exc:  # a full disk from the start
            self.abandon()
            raise BagWriteError(f"cannot write {self.path}: {exc}") from None
        self._schemas: dict[str, int] = {}
        self.stats = BagStats()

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

    def abandon(self) -> None:
        """Close the file as it is, after a write error (no summary, no ``metadata.yaml``)."""
        if not self.closed:
            self.closed = True
            with contextlib.suppress(OSError):  # its flush may fail again; the file is closed all the same
                self._stream.close()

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
