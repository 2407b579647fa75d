"""The bag's rosbag2 metadata (``metadata.yaml`` and the ``rosbag2`` record), laid out as rosbag2
Jazzy's ``YAML::convert<BagMetadata>::encode`` (``rosbag2_storage/include/rosbag2_storage/yaml.hpp``,
``src/rosbag2_storage/qos.cpp``): at version 9 each topic's ``offered_qos_profiles`` is a YAML
*sequence* of QoS maps (only the channel metadata keeps the string), an empty ``custom_data`` is
null. rosbag2 decodes version 9 that way and refuses a string there (the layout of version 8 and
earlier): :func:`legacy_qos_layout` spots such a bag, ``par4 bag recover`` rewrites it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from par4_bag.mcap_file import BagWriteError

BAG_VERSION = 9
ROS_DISTRO = "jazzy"
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE: {sec: 9223372036, nsec: 854775807}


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
