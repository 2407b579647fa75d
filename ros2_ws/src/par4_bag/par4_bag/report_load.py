"""The report's data: a run's topics decoded from a bag into arrays (``par4 report``, reprocessing).

What is read (topic names of :mod:`par4_description.names`, found under any namespace):
``servo/status`` (ServoStatus: edge_error_sq, error_norm, joint_velocities, gain, state),
``leg_edges`` and ``servo/desired_edges`` (LegEdges: the edges and the s* the servo uses; a goal
published on ``servo/goal_edges`` when the bag has no desired edges), ``servo/commands``
(Float64MultiArray), ``joint_states``, ``camera/image_raw`` and ``ground_truth/pose`` /
``servo/goal_pose`` (PoseStamped).
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.decode import DecodeError, decode, header_stamp_ns
from par4_bag.reader import Bag, TopicInfo
from par4_description import names
from par4_runtime.stamps import stamp_ns

__all__ = ["TOPICS", "TYPES", "OPTIONAL", "STATE_SERVOING", "ReportError", "Series", "RunData", "load_model",
           "model_edges_at", "render_at", "find_topic", "image_array", "parse_goal", "load_run", "pose_at"]

STATE_SERVOING = 1  # ServoStatus.STATE_SERVOING
# What the report reads: key -> relative topic name, and the type expected there.
TOPICS = {
    "image": names.IMAGE,
    "edges": names.LEG_EDGES,
    "status": names.SERVO_STATUS,
    "commands": names.SERVO_COMMANDS,
    "joints": names.JOINT_STATES,
    "pose": names.GROUND_TRUTH_POSE,
    "goal_edges": names.SERVO_GOAL_EDGES,
    "goal_pose": names.SERVO_GOAL_POSE,
    "desired_edges": names.SERVO_DESIRED_EDGES,
    "desired_joints": names.SERVO_DESIRED_JOINTS,
}
TYPES = {
    "image": "sensor_msgs/msg/Image",
    "edges": "par4_interfaces/msg/LegEdges",
    "status": "par4_interfaces/msg/ServoStatus",
    "commands": "std_msgs/msg/Float64MultiArray",
    "joints": "sensor_msgs/msg/JointState",
    "pose": "geometry_msgs/msg/PoseStamped",
    "goal_edges": "par4_interfaces/msg/LegEdges",
    "goal_pose": "geometry_msgs/msg/PoseStamped",
    "desired_edges": "par4_interfaces/msg/LegEdges",
    "desired_joints": "sensor_msgs/msg/JointState",
}
# Inputs a user may publish to the servo: their absence is not worth a note.
OPTIONAL = ("goal_edges", "goal_pose")


class ReportError(ValueError):
    """The report cannot be made (bad goal, nothing usable in the bag)."""


def load_model(bag: Bag, params_file: str | None = None) -> Any:
    """The Par4Params of the run: ``params_file``, else the bag's ``par4_params`` (what the recorder
    stored), else the packaged file; None when par4_description is not installed."""
    try:
        from par4_description.params import ParamError, load_params
    except ImportError:
        return None
    try:
        if params_file:
            return load_params(params_file)
        text = bag.custom_data.get("par4_params")
        if text:
            with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
                f.write(text)
            try:
                return load_params(f.name)
            finally:
                Path(f.name).unlink(missing_ok=True)
        return load_params()
    except (ParamError, OSError) as exc:
        raise ReportError(f"the robot/camera model cannot be loaded: {exc}") from None


def model_edges_at(params: Any, X: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(edges (8, 4): p_n and visible, axis-end pixels (4, 2, 2)) of the model at pose X, or None."""
    if params is None:
        return None
    try:
        from par4_description.lines import model_edges

        m = model_edges(params, None, np.asarray(X, dtype=float))
    except Exception:  # unreachable or degenerate pose, or the model package missing: no overlay
        return None
    edges = np.zeros((8, 4))
    edges[:, :3] = m.n_p.reshape(8, 3)
    edges[:, 3] = np.repeat(m.visible, 2).astype(float)
    return edges, np.asarray(m.end_pixels, dtype=float)


def render_at(params: Any, X: np.ndarray) -> np.ndarray | None:
    """The simulator's camera image at pose X (par4_sim's renderer), or None when unavailable."""
    if params is None:
        return None
    try:
        from par4_description.geometry import igm
        from par4_sim.render import Renderer

        return np.asarray(Renderer(params).render(igm(params.robot, X), np.asarray(X, dtype=float)).image)
    except Exception:  # no simulator installed, or the goal is not reachable: no desired image
        return None


def find_topic(bag: Bag, relative: str, type_name: str) -> TopicInfo | None:
    """The bag topic named ``relative`` under the root or any namespace, with the expected type."""
    candidates = [t for t in bag.topics.values() if t.name == "/" + relative or t.name.endswith("/" + relative)]
    candidates = [t for t in candidates if t.type_name == type_name]
    return min(candidates, key=lambda t: len(t.name)) if candidates else None


# --- data extraction ------------------------------------------------------------------------------
@dataclass
class Series:
    """One topic's decoded fields as arrays; ``log``, ``stamp`` and ``pub`` (the publish time the
    bag holds, else the log time) in ns since epoch."""

    log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    values: dict[str, np.ndarray] = field(default_factory=dict)
    pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.log.size)


@dataclass
class RunData:
    topics: dict[str, str] = field(default_factory=dict)  # key -> bag topic name
    status: Series = field(default_factory=Series)
    edges: Series = field(default_factory=Series)
    commands: Series = field(default_factory=Series)
    joints: Series = field(default_factory=Series)
    pose: Series = field(default_factory=Series)
    image_stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    image_pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    edges_by_stamp: dict[int, np.ndarray] = field(default_factory=dict)  # stamp -> (8, 4): p_n (3), valid
    goal_edges: np.ndarray | None = None  # (8, 4)
    goal_edges_stamp: int | None = None
    goal_edges_source: str = ""
    goal_ends: np.ndarray | None = None  # (4, 2, 2) axis-end pixels at the goal (model), for drawing
    params: Any = None  # the robot/camera model (Par4Params) or None
    goal: np.ndarray | None = None  # x, y, z [m], theta [rad]
    goal_source: str = ""
    images: dict[str, tuple[int, np.ndarray]] = field(default_factory=dict)  # role -> (stamp, HxW[x3] uint8)
    decode_errors: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    t0: int = 0  # time origin of the plots [ns]


def _edges_array(msg: Any) -> np.ndarray:
    out = np.zeros((8, 4))
    for k, e in enumerate(list(msg.edges)[:8]):
        out[k, :3] = np.asarray(e.normal_pixel, dtype=float)
        out[k, 3] = 1.0 if e.valid else 0.0
    return out


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def image_array(msg: Any) -> np.ndarray:
    """sensor_msgs/Image (mono8, rgb8, bgr8, mono16) -> uint8 array for display."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    enc = msg.encoding.lower()
    if enc in ("mono8", "8uc1"):
        return raw[: h * step].reshape(h, step)[:, :w].copy()
    if enc in ("rgb8", "bgr8", "8uc3"):
        img = raw[: h * step].reshape(h, step)[:, : 3 * w].reshape(h, w, 3)
        return img[:, :, ::-1].copy() if enc == "bgr8" else img.copy()
    if enc in ("mono16", "16uc1"):
        img16 = raw[: h * step].view("<u2" if not msg.is_bigendian else ">u2").reshape(h, step // 2)[:, :w]
        return (img16 >> 8).astype(np.uint8)
    raise DecodeError(f"image encoding {msg.encoding!r} is not displayed")


def parse_goal(values: Sequence[float] | str) -> np.ndarray:
    """``x y z theta_deg`` (list or string) -> (x, y, z, theta [rad]); ReportError otherwise."""
    items = values.replace(",", " ").split() if isinstance(values, str) else list(values)
    try:
        nums = [float(v) for v in items]
    except (TypeError, ValueError):
        raise ReportError(f"goal must be 'x y z theta_deg', not {values!r}") from None
    if len(nums) != 4 or not all(math.isfinite(v) for v in nums):
        raise ReportError(f"goal must be 4 finite numbers 'x y z theta_deg', not {values!r}")
    return np.array([nums[0], nums[1], nums[2], math.radians(nums[3])])


def _goal_from_files(bag: Bag) -> tuple[np.ndarray | None, str]:
    custom = bag.custom_data
    for key in ("goal", "goal_pose"):
        if key in custom:
            try:
                return parse_goal(custom[key]), f"bag metadata ({key})"
            except ReportError:
                pass
    folder = bag.path if bag.path.is_dir() else bag.path.parent
    for run_json in (folder / "run.json", folder.parent / "run.json"):
        if run_json.is_file():
            try:
                doc = json.loads(run_json.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            for key in ("goal", "goal_pose"):
                if key in doc:
                    try:
                        return parse_goal(doc[key]), str(run_json)
                    except ReportError:
                        pass
    return None, ""


def load_run(bag: Bag, goal: Sequence[float] | None = None, params_file: str | None = None) -> RunData:
    """Decode what the report needs (images: only the stamps, plus the few drawn)."""
    run = RunData()
    run.params = load_model(bag, params_file)
    found = {key: find_topic(bag, rel, TYPES[key]) for key, rel in TOPICS.items()}
    run.topics = {k: t.name for k, t in found.items() if t is not None}
    for key, rel in TOPICS.items():
        if found[key] is None and key not in OPTIONAL:
            run.notes.append(f"no {rel} ({TYPES[key]}) in the bag")
    by_name = {t.name: k for k, t in found.items() if t is not None}
    cols: dict[str, dict[str, list[Any]]] = {k: {} for k in ("status", "edges", "commands", "joints", "pose")}
    image_raw: list[tuple[int, int]] = []
    goal_pose = None
    goal_msgs: dict[str, tuple[Any, str]] = {}
    image_topic = run.topics.get("image")

    def add(key: str, name: str, value: Any) -> None:
        cols[key].setdefault(name, []).append(value)

    for m in bag.messages(topics=list(by_name)):
        key = by_name[m.topic]
        pub = m.publish_time or m.log_time  # 0: a recorder that did not store it
        if m.topic == image_topic:
            stamp = header_stamp_ns(m.data)
            if stamp is not None:
                image_raw.append((stamp, pub))
            continue
        try:
            msg = decode(m)
        except DecodeError:
            run.decode_errors[m.topic] = run.decode_errors.get(m.topic, 0) + 1
            continue
        if key in cols:
            add(key, "pub", pub)
        if key == "status":
            add(key, "log", m.log_time)
            add(key, "stamp", stamp_ns(msg.header.stamp))
            add(key, "state", int(msg.state))
            add(key, "error_norm", float(msg.error_norm))
            add(key, "edge_error_sq", np.asarray(msg.edge_error_sq, dtype=float))
            add(key, "edge_used", np.asarray(msg.edge_used, dtype=bool))
            add(key, "joint_velocities", np.asarray(msg.joint_velocities, dtype=float))
            add(key, "gain", float(msg.gain))
            add(key, "condition_number", float(msg.condition_number))
        elif key == "edges":
            add(key, "log", m.log_time)
            add(key, "stamp", stamp_ns(msg.header.stamp))
            run.edges_by_stamp[stamp_ns(msg.header.stamp)] = _edges_array(msg)
        elif key == "commands":
            add(key, "log", m.log_time)
            add(key, "stamp", m.log_time)
            add(key, "data", np.asarray(list(msg.data)[:4] + [0.0] * (4 - min(4, len(msg.data))), dtype=float))
        elif key == "joints":
            add(key, "log", m.log_time)
            add(key, "stamp", stamp_ns(msg.header.stamp))
            vel = list(msg.velocity)
            add(key, "velocity", np.asarray((vel + [math.nan] * 4)[:4], dtype=float))
            add(key, "position", np.asarray((list(msg.position) + [math.nan] * 4)[:4], dtype=float))
        elif key == "pose":
            p = msg.pose
            add(key, "log", m.log_time)
            add(key, "stamp", stamp_ns(msg.header.stamp))
            add(key, "xyzt", np.array([p.position.x, p.position.y, p.position.z, _yaw(p.orientation)]))
        elif key in ("desired_edges", "goal_edges"):
            goal_msgs[key] = (msg, m.topic)  # the last of each: the goal in use at the end
        elif key == "goal_pose":
            p = msg.pose
            goal_pose = np.array([p.position.x, p.position.y, p.position.z, _yaw(p.orientation)])

    for key, c in cols.items():
        if not c:
            continue
        s = Series(np.asarray(c.pop("log"), dtype=np.int64), np.asarray(c.pop("stamp"), dtype=np.int64))
        s.pub = np.asarray(c.pop("pub"), dtype=np.int64)
        s.values = {k: np.asarray(v) for k, v in c.items()}
        setattr(run, key, s)
    # s*: what the servo published as its goal in use, else a goal published to it
    for key in ("desired_edges", "goal_edges"):
        if key in goal_msgs:
            msg, topic = goal_msgs[key]
            run.goal_edges, run.goal_edges_stamp = _edges_array(msg), stamp_ns(msg.header.stamp)
            run.goal_edges_source = topic
            break
    if image_raw:
        arr = np.asarray(image_raw, dtype=np.int64)
        run.image_stamp, run.image_pub = arr[:, 0], arr[:, 1]
    for topic, n in run.decode_errors.items():
        run.notes.append(f"{n} messages of {topic} could not be decoded")

    # goal: --goal, then the bag metadata / run.json, then servo/goal_pose
    if goal is not None:
        run.goal, run.goal_source = parse_goal(goal), "--goal"
    else:
        run.goal, run.goal_source = _goal_from_files(bag)
        if run.goal is None and goal_pose is not None:
            run.goal, run.goal_source = goal_pose, run.topics["goal_pose"]
    starts = [a[0] for a in (run.image_stamp, run.status.stamp, run.pose.stamp) if a.size]
    run.t0 = int(min(starts)) if starts else int(bag.start_ns or 0)
    if run.goal is not None:
        at_goal = model_edges_at(run.params, run.goal)
        if at_goal is not None:
            run.goal_ends = at_goal[1]
            if run.goal_edges is None:  # the servo's s* when the goal is a pose: the model's edges there
                run.goal_edges, run.goal_edges_source = at_goal[0], "the model at the goal pose"
    _load_images(bag, run)
    return run


def pose_at(run: RunData, stamp: int) -> np.ndarray | None:
    """The true pose whose stamp is the closest to ``stamp`` (for the extent of drawn edges)."""
    if len(run.pose) == 0:
        return None
    i = int(np.argmin(np.abs(run.pose.stamp - stamp)))
    return run.pose.values["xyzt"][i]


def _load_images(bag: Bag, run: RunData) -> None:
    """Decode the initial, final and (when it was recorded) desired images."""
    topic = run.topics.get("image")
    if topic is None or run.image_stamp.size == 0:
        return
    first = int(run.image_stamp[0])
    if run.edges_by_stamp:  # the first image with a detected edge (the tracker may start on frame 1)
        first = next((int(s) for s in run.image_stamp if s in run.edges_by_stamp
                      and run.edges_by_stamp[int(s)][:, 3].any()), first)
    wanted = {"initial": first, "final": int(run.image_stamp[-1])}
    if run.goal_edges_stamp and np.any(run.image_stamp == run.goal_edges_stamp):
        wanted["desired"] = run.goal_edges_stamp
    want_stamps = set(wanted.values())
    got: dict[int, np.ndarray] = {}
    for m in bag.messages(topics=[topic]):
        stamp = header_stamp_ns(m.data)
        if stamp not in want_stamps or stamp in got:
            continue
        try:
            got[stamp] = image_array(decode(m))
        except DecodeError as exc:
            run.notes.append(f"image at {stamp}: {exc}")
        if len(got) == len(want_stamps):
            break
    for role, stamp in wanted.items():
        if stamp in got:
            run.images[role] = (stamp, got[stamp])
    if "desired" not in run.images and run.goal is not None:
        img = render_at(run.params, run.goal)
        if img is not None:
            run.images["desired"] = (-1, img)  # stamp -1: rendered, not recorded
