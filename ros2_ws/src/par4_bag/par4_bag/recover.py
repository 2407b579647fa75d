"""Rebuild a readable, indexed bag from a recording that was killed (no rclpy).

A recorder killed with SIGKILL leaves an MCAP file without summary and footer and no
``metadata.yaml``: the standard readers refuse it. Its complete chunks can still be streamed; this
module copies every schema, channel and message found up to the first incomplete record into a
new file written properly (chunks, indexes, summary, ``rosbag2`` metadata record) and writes
``metadata.yaml``. In place, the damaged file is kept beside the new one as ``<name>.truncated``.
"""

from __future__ import annotations

import contextlib
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema

from par4_bag.mcap_writer import START_METADATA, BagWriter, write_metadata_yaml
from par4_bag.reader import BagError, _check_magic, _stream_records, open_bag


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
    writer = BagWriter(out_dir, compression=compression)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    n = 0
    for record in _stream_records(mcap_path, problems):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            schema = schemas.get(record.schema_id)
            writer.add_channel(
                record.topic,
                schema.name if schema is not None else "",
                schema.encoding if schema is not None else "",
                bytes(schema.data) if schema is not None else b"",
                record.metadata,
            )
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
