"""Read a bag: a rosbag2 folder (``metadata.yaml`` + ``.mcap``) or a bare ``.mcap`` file (no rclpy).

:func:`open_bag` never lets a reader exception through: a missing path, a foreign file or a
folder without a bag raise :class:`BagError` with one clear sentence. A file without its summary
(a recording killed with SIGKILL) is read by streaming its records up to the first damaged one;
:attr:`Bag.complete` is then False and :attr:`Bag.problems` says what was skipped.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
# What a damaged or truncated file can raise inside the mcap library (and zstd/lz4 below it).
READ_ERRORS: tuple[type[BaseException], ...] = (McapError, EOFError, OSError, ValueError, KeyError, IndexError,
                                                 MemoryError, RuntimeError, AssertionError, struct.error)
try:
    import zstandard

    READ_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    pass


class BagError(Exception):
    """The path is not a readable bag; the message says why in one sentence."""


@dataclass
class TopicInfo:
    name: str
    type_name: str
    count: int = 0
    message_encoding: str = "cdr"
    schema_encoding: str = ""
    definition: str = ""
    qos: str = ""  # offered_qos_profiles string
    type_hash: str = ""
    channel_ids: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int  # receive time [ns since epoch]
    publish_time: int
    sequence: int
    data: bytes
    definition: str = ""  # the channel's ros2msg schema text ('' when it has none): see par4_bag.decode


@dataclass
class _FileContent:
    path: Path
    complete: bool
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int]
    start_ns: int | None
    end_ns: int | None
    metadata: dict[str, dict[str, str]]
    chunk_indexes: list[Any] = field(default_factory=list)
    times: dict[int, tuple[int, int]] = field(default_factory=dict)  # channel -> (first, last) log time


def _check_magic(path: Path) -> None:
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise BagError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head.startswith(MCAP_MAGIC):
        return
    if head.startswith(SQLITE_MAGIC):
        raise BagError(f"{path} is a rosbag2 sqlite3 file; only MCAP bags are supported")
    if not head:
        raise BagError(f"{path} is empty (not an MCAP file)")
    raise BagError(f"{path} is not an MCAP file (unknown format)")


def _scan(path: Path, problems: list[str]) -> _FileContent:
    """Read the summary, or stream the records when there is none (truncated file)."""
    with path.open("rb") as f:
        try:
            reader = SeekingReader(f)
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except READ_ERRORS:
            summary = None
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            return _FileContent(
                path, True, dict(summary.schemas), dict(summary.channels), dict(st.channel_message_counts),
                st.message_start_time if st.message_count else None,
                st.message_end_time if st.message_count else None, metadata, list(summary.chunk_indexes),
            )
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    meta: dict[str, dict[str, str]] = {}
    times: dict[int, tuple[int, int]] = {}
    start = end = None
    n = 0
    for record in _stream_records(path, problems):
        if isinstance(record, Message):
            cid, t = record.channel_id, record.log_time
            counts[cid] = counts.get(cid, 0) + 1
            first, last = times.get(cid, (t, t))
            times[cid] = (min(first, t), max(last, t))
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
            n += 1
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Metadata):
            meta[record.name] = dict(record.metadata)
    problems.append(
        f"{path.name} has no summary (recording interrupted?): {n} messages read from its complete chunks; "
        "`par4 bag recover` rebuilds an indexed bag"
    )
    return _FileContent(path, False, schemas, channels, counts, start, end, meta, [], times)


def _index_times(content: _FileContent) -> dict[int, tuple[int, int]]:
    """(first, last) log time of each channel from the message indexes (no chunk decompressed)."""
    times: dict[int, tuple[int, int]] = {}
    with content.path.open("rb") as f:
        for ci in content.chunk_indexes:
            for cid, offset in ci.message_index_offsets.items():
                f.seek(offset + 9)  # opcode (1) + record length (8)
                head = f.read(6)
                if len(head) < 6:
                    continue
                _cid, length = struct.unpack("<HI", head)
                stamps = np.frombuffer(f.read(length), dtype="<u8")[0::2]
                if stamps.size == 0:
                    continue
                lo, hi = int(stamps.min()), int(stamps.max())
                first, last = times.get(cid, (lo, hi))
                times[cid] = (min(first, lo), max(last, hi))
    return times


def _stream_records(path: Path, problems: list[str]) -> Iterator[Any]:
    """Every record up to the end of the file or the first damaged one (noted in ``problems``)."""
    with path.open("rb") as f:
        stream = io.BufferedReader(f, buffer_size=1 << 20)
        records = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 31).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except READ_ERRORS as exc:
                where = f.tell()
                problems.append(f"{path.name}: stopped reading at byte {where} ({type(exc).__name__}: {exc})")
                return
            yield record


class Bag:
    """An opened bag: topics, counts, times, custom metadata; :meth:`messages` iterates."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.problems: list[str] = []
        self.metadata: dict[str, Any] | None = None
        if not self.path.exists():
            raise BagError(f"no such bag: {self.path}")
        if self.path.is_dir():
            self.bag_dir: Path | None = self.path
            self.files = self._files_of_dir(self.path)
        else:
            self.bag_dir = self.path.parent if (self.path.parent / "metadata.yaml").exists() else None
            self.files = [self.path]
            if self.bag_dir is not None:
                self._read_metadata_yaml(self.bag_dir)
        for f in self.files:
            _check_magic(f)
        self._content = [_scan(f, self.problems) for f in self.files]
        self.complete = all(c.complete for c in self._content)
        self.topics = self._topics()

    # --- opening -------------------------------------------------------------------------------
    def _read_metadata_yaml(self, bag_dir: Path) -> None:
        path = bag_dir / "metadata.yaml"
        if not path.exists():
            return
        try:
            doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
            self.metadata = dict(doc["rosbag2_bagfile_information"])
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            self.problems.append(f"{path} is unreadable ({type(exc).__name__}); using the .mcap files alone")
            self.metadata = None

    def _files_of_dir(self, bag_dir: Path) -> list[Path]:
        self._read_metadata_yaml(bag_dir)
        if self.metadata is not None:
            names = self.metadata.get("relative_file_paths") or []
            files = [bag_dir / Path(str(n)).name for n in names]
            missing = [f.name for f in files if not f.exists()]
            if files and not missing:
                return files
            if missing:
                self.problems.append(f"metadata.yaml lists missing files {missing}; using the .mcap files present")
        found = sorted(bag_dir.glob("*.mcap"))
        if not found:
            raise BagError(f"{bag_dir} holds no .mcap file (not a bag folder)")
        if self.metadata is None:
            self.problems.append(f"{bag_dir} has no metadata.yaml; read from the .mcap files")
        return found

    def _topics(self) -> dict[str, TopicInfo]:
        topics: dict[str, TopicInfo] = {}
        for content in self._content:
            for cid, ch in sorted(content.channels.items()):
                schema = content.schemas.get(ch.schema_id)
                info = topics.get(ch.topic)
                if info is None:
                    info = TopicInfo(
                        name=ch.topic,
                        type_name=schema.name if schema is not None else "",
                        message_encoding=ch.message_encoding,
                        schema_encoding=schema.encoding if schema is not None else "",
                        definition=schema.data.decode("utf-8", "replace") if schema is not None else "",
                        qos=ch.metadata.get("offered_qos_profiles", ""),
                        type_hash=ch.metadata.get("topic_type_hash", ""),
                    )
                    topics[ch.topic] = info
                info.channel_ids.append(cid)
                info.count += content.counts.get(cid, 0)
        return topics

    # --- properties ----------------------------------------------------------------------------
    @property
    def start_ns(self) -> int | None:
        starts = [c.start_ns for c in self._content if c.start_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        ends = [c.end_ns for c in self._content if c.end_ns is not None]
        return max(ends) if ends else None

    @property
    def duration_ns(self) -> int:
        s, e = self.start_ns, self.end_ns
        return 0 if s is None or e is None else e - s

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.files)

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of metadata.yaml, else of the file's ``rosbag2`` metadata record."""
        if self.metadata and isinstance(self.metadata.get("custom_data"), dict):
            return {str(k): str(v) for k, v in self.metadata["custom_data"].items()}
        for content in self._content:
            record = content.metadata.get("rosbag2")
            if record and "serialized_metadata" in record:
                try:
                    doc = yaml.safe_load(record["serialized_metadata"]) or {}
                    return {str(k): str(v) for k, v in (doc.get("custom_data") or {}).items()}
                except (yaml.YAMLError, AttributeError):
                    return {}
        return {}

    def topic(self, name: str) -> TopicInfo:
        """The topic ``name`` (leading '/' optional); BagError listing the topics when unknown."""
        key = name if name.startswith("/") else "/" + name
        if key in self.topics:
            return self.topics[key]
        if name in self.topics:
            return self.topics[name]
        raise BagError(f"topic {name!r} is not in the bag (topics: {', '.join(sorted(self.topics)) or 'none'})")

    def topic_times(self) -> dict[str, tuple[int, int]]:
        """(first, last) log time [ns] of each topic that has messages."""
        out: dict[str, tuple[int, int]] = {}
        for content in self._content:
            if content.complete and not content.times:
                try:
                    content.times = _index_times(content)
                except READ_ERRORS as exc:
                    self.problems.append(f"{content.path.name}: message index unreadable ({exc})")
            for cid, (first, last) in content.times.items():
                ch = content.channels.get(cid)
                if ch is None:
                    continue
                a, b = out.get(ch.topic, (first, last))
                out[ch.topic] = (min(a, first), max(b, last))
        return out

    # --- messages ------------------------------------------------------------------------------
    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (file order for a file without summary); ``end_ns`` exclusive.

        A damaged chunk ends the iteration (noted in :attr:`problems`) instead of raising.
        """
        wanted = None if topics is None else {self.topic(t).name for t in topics}
        for content in self._content:
            yield from self._file_messages(content, wanted, start_ns, end_ns)

    def _file_messages(
        self, content: _FileContent, wanted: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[BagMessage]:
        types = {cid: (ch.topic, *_schema_of(content.schemas.get(ch.schema_id)))
                 for cid, ch in content.channels.items()}
        if content.complete:
            with content.path.open("rb") as f:
                it = SeekingReader(f, validate_crcs=True).iter_messages(
                    topics=list(wanted) if wanted is not None else None, starting_at=start_ns, ending_before=end_ns
                )
                while True:
                    try:
                        _schema, channel, msg = next(it)
                    except StopIteration:
                        return
                    except READ_ERRORS as exc:
                        self.problems.append(f"{content.path.name}: damaged chunk, reading stopped ({exc})")
                        return
                    _topic, type_name, text = types.get(msg.channel_id, ("", "", ""))
                    yield BagMessage(channel.topic, type_name, msg.log_time, msg.publish_time, msg.sequence, msg.data,
                                     text)
            return
        for record in _stream_records(content.path, []):
            if not isinstance(record, Message) or record.channel_id not in types:
                continue
            topic, type_name, text = types[record.channel_id]
            if wanted is not None and topic not in wanted:
                continue
            t = record.log_time
            if (start_ns is not None and t < start_ns) or (end_ns is not None and t >= end_ns):
                continue
            yield BagMessage(topic, type_name, record.log_time, record.publish_time, record.sequence, record.data,
                             text)


def _schema_of(schema: Schema | None) -> tuple[str, str]:
    """(type name, ros2msg text) of a schema record; the text is '' for another encoding."""
    if schema is None:
        return "", ""
    text = schema.data.decode("utf-8", "replace") if schema.encoding == "ros2msg" else ""
    return schema.name, text


def open_bag(path: str | Path) -> Bag:
    """Open a bag folder or an ``.mcap`` file; BagError (one sentence) when it is not readable."""
    try:
        return Bag(path)
    except BagError:
        raise
    except READ_ERRORS as exc:
        raise BagError(f"{path} cannot be read ({type(exc).__name__}: {exc})") from None
