"""Rebuild a readable, indexed bag from a recording that was killed (no rclpy).

A recorder killed with SIGKILL leaves an MCAP file without summary and footer and no
``metadata.yaml``: the standard readers refuse it. Its complete records can still be read; this
module copies every schema, channel and message of every intact record into a new file written
properly (chunks, indexes, summary, ``rosbag2`` metadata record) and writes ``metadata.yaml``. A
damaged chunk (bad CRC, undecodable) is skipped and the next record read; a damaged record header
(its length no longer fits) is skipped up to the next chunk that decodes (:func:`salvage_records`);
each loss is listed in the result's problems. In place, the damaged file is kept beside the new one
as ``<name>.truncated``; nothing is left of a recovery that failed.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from par4_bag.mcap_writer import START_METADATA, BagWriter, write_metadata_yaml
from par4_bag.reader import READ_ERRORS, BagError, _check_magic, open_bag


@dataclass
class RecoverResult:
    bag_dir: Path
    action: str  # 'recovered', 'metadata' (file was complete, metadata.yaml rebuilt) or 'nothing'
    messages: int = 0
    topics: int = 0
    problems: list[str] = field(default_factory=list)


def _locate(path: Path) -> tuple[Path, Path]:
    """(bag folder, the one .mcap file) of a folder or a file path."""
    if not path.exists():
        raise BagError(f"no such bag: {path}")
    if path.is_file():
        return path.parent, path
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path} holds no .mcap file (not a bag folder)")
    if len(files) > 1:
        raise BagError(f"{path} holds several .mcap files; give the one to recover")
    return path, files[0]


def recover(path: str | Path, output: str | Path | None = None, compression: str = "zstd") -> RecoverResult:
    """Recover the bag at ``path`` in place, or into the new folder ``output``."""
    bag_dir, mcap_path = _locate(Path(path))
    _check_magic(mcap_path)
    bag = open_bag(mcap_path)
    legacy = _legacy_layout(bag)
    if bag.complete and output is None and not legacy:
        if (bag_dir / "metadata.yaml").exists() and bag.metadata is not None:
            return RecoverResult(bag_dir, "nothing", bag.message_count, len(bag.topics))
        _rebuild_metadata_yaml(bag_dir, mcap_path)
        return RecoverResult(bag_dir, "metadata", bag.message_count, len(bag.topics), list(bag.problems))

    out_dir = Path(output) if output is not None else bag_dir / ".recovering"
    if out_dir.exists():
        if output is not None:
            raise BagError(f"output {out_dir} exists already")
        shutil.rmtree(out_dir)
    problems: list[str] = []
    custom: dict[str, str] = {}
    writer: BagWriter | None = None
    try:
        writer = BagWriter(out_dir, compression=compression)
        n, channels = _copy(mcap_path, writer, problems, custom, legacy)
    except BaseException:
        if writer is not None:
            writer.abandon()
        shutil.rmtree(out_dir, ignore_errors=True)  # a failed recovery leaves nothing half-written
        raise
    if output is not None:
        return RecoverResult(out_dir, "recovered", n, len(channels), problems)
    # in place: keep the damaged file, put the new one under the original name
    kept = mcap_path.with_name(mcap_path.name + (".v9-qos-string" if legacy and bag.complete else ".truncated"))
    mcap_path.replace(kept)
    (out_dir / writer.path.name).replace(mcap_path)
    info = writer.metadata()
    info["relative_file_paths"] = [mcap_path.name]
    for f in info["files"]:
        f["path"] = mcap_path.name
    write_metadata_yaml(bag_dir, info)
    shutil.rmtree(out_dir)
    return RecoverResult(bag_dir, "recovered", n, len(channels), problems)


def _copy(mcap_path: Path, writer: BagWriter, problems: list[str], custom: dict[str, str],
          legacy: bool = False) -> tuple[int, dict]:
    """Copy every intact schema, channel and message of ``mcap_path`` into ``writer`` and close it
    (``legacy``: the custom data of a former-layout ``rosbag2`` record is carried over)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}

    def add(channel: Channel) -> None:
        channels[channel.id] = channel
        schema = schemas.get(channel.schema_id)
        writer.add_channel(
            channel.topic,
            schema.name if schema is not None else "",
            schema.encoding if schema is not None else "",
            bytes(schema.data) if schema is not None else b"",
            channel.metadata,
        )

    # Pass 1, records outside chunks only (this project's writer puts schemas and channels there, and
    # a complete file repeats them in its summary): a damaged channel record then loses nothing.
    found: dict[int, Channel] = {}
    for record in salvage_records(mcap_path, [], chunks=False):
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            found.setdefault(record.id, record)
    for cid in sorted(found):
        add(found[cid])
    n = 0
    for record in salvage_records(mcap_path, problems):
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            if record.id not in channels:
                add(record)
        elif isinstance(record, Message) and record.channel_id in channels:
            writer.write(channels[record.channel_id].topic, bytes(record.data), record.log_time,
                         record.publish_time, record.sequence)
            n += 1
        elif isinstance(record, Metadata) and record.name == START_METADATA:
            custom.update(record.metadata)
        elif isinstance(record, Metadata) and record.name == "rosbag2" and legacy:
            custom.update(_record_custom_data(record.metadata))
    custom["par4_recovered_from"] = mcap_path.name
    writer.close(custom)
    return n, channels


_MAGIC = b"\x89MCAP0\r\n"
_FOOTER, _CHUNK = 0x02, 0x06
_OPCODES = frozenset(range(0x01, 0x10))
_COMPRESSIONS = (b"", b"zstd", b"lz4")


def _plausible_chunk(data: mmap.mmap | bytes, pos: int) -> bool:
    """A chunk record header at ``pos`` whose length fits the file and whose compression is known."""
    n = len(data)
    if pos + 9 + 32 > n or data[pos] != _CHUNK:
        return False
    length = struct.unpack_from("<Q", data, pos + 1)[0]
    if pos + 9 + length > n:
        return False
    name_len = struct.unpack_from("<I", data, pos + 9 + 28)[0]
    return name_len <= 4 and bytes(data[pos + 9 + 32:pos + 9 + 32 + name_len]) in _COMPRESSIONS


def _decode(record: bytes) -> list:
    """Every record inside one MCAP record (a chunk's content, CRC checked); raises on damage."""
    stream = io.BytesIO(record)
    out = []
    try:
        for r in StreamReader(stream, skip_magic=True, validate_crcs=True).records:
            out.append(r)
    except EndOfFile:
        if stream.tell() < len(record):
            raise
    return out


def salvage_records(path: Path, problems: list[str], chunks: bool = True) -> Iterator[Any]:
    """Every record of every intact top-level record of an MCAP file (summary included), in order.

    A record that does not decode (a chunk with a bad CRC or compressed data, a damaged message) is
    skipped; a header whose opcode or length is impossible is skipped up to the next plausible chunk
    that decodes. Each loss is appended to ``problems`` with its byte range. ``chunks`` False:
    chunks are stepped over, not decoded (their records are not yielded).
    """
    with path.open("rb") as f:
        size = path.stat().st_size
        if size < len(_MAGIC):
            problems.append(f"{path.name}: {size} bytes, not an MCAP file")
            return
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield from _walk(data, path.name, problems, chunks)
            if not chunks and (start := summary_start(data)) is not None:
                # The summary repeats every schema and channel: read it where the footer says it
                # is, even when damage before it stopped the walk (its losses are the walk's, said once).
                yield from _walk(data, path.name, [], chunks, start)
        finally:
            data.close()


def summary_start(data: mmap.mmap | bytes) -> int | None:
    """Where the summary section begins, by the footer (the last record, before the closing magic),
    or None when the file has no intact footer pointing inside it."""
    n = len(data)
    pos = n - len(_MAGIC) - 29  # footer: opcode, length 20, summary_start, summary_offset_start, crc
    if pos < len(_MAGIC) or bytes(data[n - len(_MAGIC):]) != _MAGIC or data[pos] != _FOOTER:
        return None
    if struct.unpack_from("<Q", data, pos + 1)[0] != 20:
        return None
    start = struct.unpack_from("<Q", data, pos + 9)[0]
    return start if len(_MAGIC) < start < pos else None


def _walk(data: mmap.mmap, name: str, problems: list[str], chunks: bool = True, start: int | None = None
          ) -> Iterator[Any]:
    n, pos = len(data), len(_MAGIC) if start is None else start
    while pos + 9 <= n:
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        end = pos + 9 + length
        if op == _CHUNK and not chunks and end <= n:
            pos = end
            continue
        if op in _OPCODES and end <= n:
            try:
                records = _decode(bytes(data[pos:end]))
            except READ_ERRORS as exc:
                problems.append(f"{name}: skipped a damaged record (opcode {op:#04x}) at bytes {pos}-{end} "
                                f"({type(exc).__name__}: {exc})")
                pos = end
                continue
            yield from records
            if op == _FOOTER:
                return
            pos = end
            continue
        nxt = pos + 1
        while True:  # the next chunk that decodes
            nxt = data.find(bytes([_CHUNK]), nxt)
            if nxt < 0 or _plausible_chunk(data, nxt) and _decodes(data, nxt):
                break
            nxt += 1
        if nxt < 0:
            if end > n and op in _OPCODES:
                problems.append(f"{name}: stopped at byte {pos}: the last record is incomplete (file ends at {n})")
            else:
                problems.append(f"{name}: skipped bytes {pos}-{n}: damaged record header, no intact chunk after it")
            return
        problems.append(f"{name}: skipped bytes {pos}-{nxt}: damaged record header (opcode {op:#04x}, "
                        f"length {length})")
        pos = nxt
    if pos < n:
        problems.append(f"{name}: stopped at byte {pos}: {n - pos} bytes of an incomplete record")


def _decodes(data: mmap.mmap, pos: int) -> bool:
    length = struct.unpack_from("<Q", data, pos + 1)[0]
    try:
        _decode(bytes(data[pos:pos + 9 + length]))
    except READ_ERRORS:
        return False
    return True


def _rebuild_metadata_yaml(bag_dir: Path, mcap_path: Path) -> None:
    """metadata.yaml of a complete file: from its ``rosbag2`` record, else from its summary."""
    import yaml

    bag = open_bag(mcap_path)
    from par4_bag.mcap_writer import BagStats, TopicRecord, bag_metadata

    stats = BagStats(bag.message_count, bag.start_ns, bag.end_ns)
    for i, t in enumerate(bag.topics.values()):
        stats.topics[t.name] = TopicRecord(t.name, t.type_name, i + 1, t.qos, t.type_hash, t.count)
    info = bag_metadata(mcap_path.name, stats, bag.custom_data)
    for content in bag._content:  # prefer what the writer itself recorded, when it is there
        record = content.metadata.get("rosbag2")
        if record and "serialized_metadata" in record:
            with contextlib.suppress(yaml.YAMLError, TypeError, ValueError):
                info = dict(yaml.safe_load(record["serialized_metadata"]))
    info["relative_file_paths"] = [mcap_path.name]
    write_metadata_yaml(bag_dir, info)


def _legacy_layout(bag: object) -> bool:
    """A complete bag whose metadata.yaml or ``rosbag2`` record has version 9 with QoS strings
    (rosbag2 Jazzy refuses it): it is rewritten whole, the old file kept as ``.v9-qos-string``."""
    import yaml

    from par4_bag.mcap_writer import legacy_qos_layout

    if bag.metadata is not None and legacy_qos_layout(bag.metadata):
        return True
    for content in bag._content:
        text = (content.metadata.get("rosbag2") or {}).get("serialized_metadata")
        if text:
            with contextlib.suppress(yaml.YAMLError, TypeError, ValueError, AttributeError):
                if legacy_qos_layout(yaml.safe_load(text) or {}):
                    return True
    return False


def _record_custom_data(record: dict[str, str]) -> dict[str, str]:
    """``custom_data`` of a ``rosbag2`` metadata record (empty when unreadable)."""
    import yaml

    with contextlib.suppress(yaml.YAMLError, TypeError, ValueError, AttributeError):
        doc = yaml.safe_load(record.get("serialized_metadata", "")) or {}
        return {str(k): str(v) for k, v in (doc.get("custom_data") or {}).items()}
    return {}
