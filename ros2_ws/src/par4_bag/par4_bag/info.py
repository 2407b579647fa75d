"""``par4 bag info``: what ``ros2 bag info`` prints, plus per-topic rates (no rclpy)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from par4_bag.reader import Bag


@dataclass
class TopicSummary:
    name: str
    type_name: str
    count: int
    rate_hz: float  # (count - 1) / (last - first) of the log times; 0 with fewer than 2 messages
    serialization_format: str
    schema: str  # 'ros2msg', or '' when the bag holds no definition for the type


@dataclass
class BagSummary:
    path: str
    files: list[str]
    size_bytes: int
    storage_id: str
    ros_distro: str
    complete: bool
    duration_s: float
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: list[TopicSummary]
    custom_data: dict[str, str]
    problems: list[str]


def summarize(bag: Bag) -> BagSummary:
    times = bag.topic_times()
    topics = []
    for t in sorted(bag.topics.values(), key=lambda t: t.name):
        first, last = times.get(t.name, (0, 0))
        span = (last - first) / 1e9
        rate = (t.count - 1) / span if t.count > 1 and span > 0 else 0.0
        topics.append(TopicSummary(t.name, t.type_name, t.count, rate, t.message_encoding, t.schema_encoding))
    meta = bag.metadata or {}
    return BagSummary(
        path=str(bag.path),
        files=[f.name for f in bag.files],
        size_bytes=bag.size_bytes,
        storage_id="mcap",
        ros_distro=str(meta.get("ros_distro", "")),
        complete=bag.complete,
        duration_s=bag.duration_ns / 1e9,
        start_ns=bag.start_ns,
        end_ns=bag.end_ns,
        message_count=bag.message_count,
        topics=topics,
        custom_data={k: v for k, v in bag.custom_data.items() if k != "par4_params"},
        problems=list(bag.problems),
    )


def human_size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} GiB"


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    when = datetime.fromtimestamp(ns / 1e9, tz=UTC)
    return f"{when:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"


def format_summary(s: BagSummary) -> str:
    """The text of ``par4 bag info`` (layout of ``ros2 bag info``, with rates)."""
    lines = [
        f"Files:             {', '.join(s.files)}",
        f"Bag size:          {human_size(s.size_bytes)}",
        f"Storage id:        {s.storage_id}",
        f"ROS Distro:        {s.ros_distro or '-'}",
        f"Complete:          {'yes' if s.complete else 'no (no summary: run `par4 bag recover`)'}",
        f"Duration:          {s.duration_s:.3f}s",
        f"Start:             {_stamp(s.start_ns)}",
        f"End:               {_stamp(s.end_ns)}",
        f"Messages:          {s.message_count}",
    ]
    width = max((len(t.name) for t in s.topics), default=0)
    twidth = max((len(t.type_name) for t in s.topics), default=0)
    for i, t in enumerate(s.topics):
        head = "Topic information: " if i == 0 else " " * 19
        lines.append(
            f"{head}Topic: {t.name:<{width}} | Type: {t.type_name:<{twidth}} | Count: {t.count:>7} | "
            f"Rate: {t.rate_hz:8.2f} Hz | Serialization Format: {t.serialization_format}"
            + ("" if t.schema else " | no message definition")
        )
    if not s.topics:
        lines.append("Topic information: (none)")
    for key, value in sorted(s.custom_data.items()):
        lines.append(f"Custom data:       {key}: {value if len(value) < 200 else value[:200] + '...'}")
    return "\n".join(lines)


def summary_dict(s: BagSummary) -> dict[str, Any]:
    return asdict(s)
