"""Recorded goals ("teach by showing"): a LegEdges message from a bag or a YAML file.

- A bag (rosbag2 folder or ``.mcap``, read with :mod:`par4_bag.reader`): the LegEdges message on
  ``topic`` at ``time`` seconds from the bag's start (the last one at or before it; a negative time
  takes the last message), and, if the bag has joint states, the joint positions whose stamp is the
  closest not after the edges' stamp (the desired configuration's q*, for the desired/mean
  interaction).
- A YAML file: one LegEdges message as ``ros2 topic echo`` prints it (the first document), with an
  optional top-level ``joint_positions: [q1, q2, q3, q4]`` (rad).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from par4_description import names
from par4_interfaces.msg import LegEdge, LegEdges
from par4_runtime.joint_states import joints_from_msg
from par4_runtime.stamps import StampedBuffer, stamp_ns

__all__ = ["GoalFileError", "load_goal_edges"]


class GoalFileError(ValueError):
    """The goal file cannot be read or holds no usable LegEdges (one sentence)."""


def load_goal_edges(path: str | Path, topic: str = names.LEG_EDGES, time: float = -1.0) -> tuple[
    LegEdges, np.ndarray | None, str
]:
    """-> (edges message, q* (4,) or None, description). Raises GoalFileError."""
    p = Path(path)
    if not p.exists():
        raise GoalFileError(f"goal file {p} does not exist")
    if p.is_file() and p.suffix in (".yaml", ".yml"):
        return _from_yaml(p)
    return _from_bag(p, topic, time)


def _from_yaml(p: Path) -> tuple[LegEdges, np.ndarray | None, str]:
    try:
        doc = next(iter(yaml.safe_load_all(p.read_text(encoding="utf-8"))), None)
    except (OSError, yaml.YAMLError) as exc:
        raise GoalFileError(f"goal file {p} is not readable YAML ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("edges"), list):
        raise GoalFileError(f"goal file {p}: expected a LegEdges message (a mapping with 'edges')")
    msg = LegEdges()
    try:
        for e in doc["edges"]:
            msg.edges.append(LegEdge(leg=int(e["leg"]), edge=int(e["edge"]), valid=bool(e["valid"]),
                                     normal_pixel=[float(v) for v in e["normal_pixel"]],
                                     normal_camera=[float(v) for v in e["normal_camera"]]))
    except (KeyError, TypeError, ValueError, AssertionError) as exc:
        raise GoalFileError(f"goal file {p}: malformed edge ({type(exc).__name__}: {exc})") from None
    q = None
    if "joint_positions" in doc:
        try:
            q = np.array([float(v) for v in doc["joint_positions"]])
        except (TypeError, ValueError):
            raise GoalFileError(f"goal file {p}: joint_positions must be 4 numbers") from None
        if q.shape != (4,):
            raise GoalFileError(f"goal file {p}: joint_positions must be 4 numbers")
    return msg, q, f"{p.name}"


def _from_bag(p: Path, topic: str, time: float) -> tuple[LegEdges, np.ndarray | None, str]:
    from par4_bag.decode import DecodeError, deserialize  # by the bag's schema where it differs
    from par4_bag.reader import BagError, open_bag  # the project's bag reader (no rclpy)

    try:
        bag = open_bag(p)
        info = bag.topic(topic)
        if info.type_name not in ("par4_interfaces/msg/LegEdges", ""):
            raise GoalFileError(f"goal bag {p}: topic {topic} has type {info.type_name}, not LegEdges")
        limit = None if time < 0 else (bag.start_ns or 0) + int(time * 1e9)
        chosen = None
        for m in bag.messages([topic]):
            if limit is not None and m.log_time > limit:
                break
            chosen = m
        if chosen is None:
            raise GoalFileError(f"goal bag {p}: no LegEdges on {topic} at or before t = {time} s")
        edges = deserialize(chosen.type_name or "par4_interfaces/msg/LegEdges", chosen.data, chosen.definition)
        q = None
        js_topics = [t for t in bag.topics if t.lstrip("/") == names.JOINT_STATES]
        if js_topics:
            joints = StampedBuffer(capacity=None)
            for m in bag.messages(js_topics):
                try:
                    js = deserialize(m.type_name or "sensor_msgs/msg/JointState", m.data, m.definition)
                except DecodeError:
                    continue  # one unreadable joint state loses that sample, not the goal
                joints.add(stamp_ns(js.header.stamp), js)
            best = joints.at_or_before(stamp_ns(edges.header.stamp))
            if best is not None:
                q, _ = joints_from_msg(best[1])
    except (BagError, DecodeError) as exc:
        raise GoalFileError(f"goal bag: {exc}") from None
    when = "last" if time < 0 else f"t = {time} s"
    return edges, q, f"{p.name} ({topic}, {when})"
