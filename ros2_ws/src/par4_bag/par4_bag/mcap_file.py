"""The MCAP file itself (spec v0), written without the mcap library's per-record overhead: records in
the data section, messages in compressed chunks with their indexes, then the summary and footer.
The bag around it (topics, rosbag2 metadata, ``metadata.yaml``) is :mod:`par4_bag.mcap_writer`."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import IO, Any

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

COMPRESSIONS = ("zstd", "lz4", "none")
MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time


class BagWriteError(RuntimeError):
    """The bag cannot be created or written (folder exists, bad option, disk error)."""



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
