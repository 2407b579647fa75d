"""``par4 report BAG``: figures (PNG, matplotlib Agg) and a summary table (Markdown, JSON) of a run.

What is read (topic names of :mod:`par4_description.names`, found under any namespace):
``servo/status`` (ServoStatus: edge_error_sq, error_norm, joint_velocities, gain, state),
``leg_edges`` and ``servo/goal_edges`` (LegEdges), ``servo/commands`` (Float64MultiArray),
``joint_states``, ``camera/image_raw`` and ``ground_truth/pose`` / ``servo/goal_pose`` (PoseStamped).

Figures (every one is always written; a panel says so when its data is not in the bag):

- ``edge_error_sq.png``: e_ij^T e_ij of each edge against time (log scale);
- ``error_norm.png``: ||e|| on a log scale, with the fitted exponential decay
  ``||e(t)|| ~ ||e(t_0)|| exp(-rate (t - t_0))`` over the SERVOING cycles; with V = -lambda N+ e the
  expected rate is lambda (seed eq. 44-45: e_dot = -lambda e);
- ``joint_velocities.png``: the commanded qdot (status) and the measured one (joint_states);
- ``pose_error.png``: position [mm] and theta [deg] error of the true pose against the goal;
- ``latency.png``: image receive -> edges / status / command receive, from the bag's log times;
- ``frame_drops.png``: gaps between consecutive image stamps (k missing frames = gap / period - 1);
- ``images.png``: the initial, desired and final camera images with detected (green) and desired
  (red, dashed) edges.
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

from par4_bag.decode import DecodeError, deserialize, header_stamp_ns
from par4_bag.reader import Bag, TopicInfo
from par4_runtime.stamps import stamp_ns

FIGURES = (
    "edge_error_sq.png",
    "error_norm.png",
    "joint_velocities.png",
    "pose_error.png",
    "latency.png",
    "frame_drops.png",
    "images.png",
)
STATE_SERVOING = 1
EDGE_LABELS = [f"e{leg}{edge}" for leg in range(1, 5) for edge in (1, 2)]

# Relative topic names (par4_description.names), with a fallback when that package is absent.
try:
    from par4_description import names as _names

    TOPICS = {
        "image": _names.IMAGE,
        "edges": _names.LEG_EDGES,
        "status": _names.SERVO_STATUS,
        "commands": _names.SERVO_COMMANDS,
        "joints": _names.JOINT_STATES,
        "pose": _names.GROUND_TRUTH_POSE,
        "goal_edges": _names.SERVO_GOAL_EDGES,
        "goal_pose": _names.SERVO_GOAL_POSE,
        "desired_edges": _names.SERVO_DESIRED_EDGES,
        "desired_joints": _names.SERVO_DESIRED_JOINTS,
    }
except ImportError:  # pragma: no cover - the workspace always has it
    TOPICS = {
        "image": "camera/image_raw", "edges": "leg_edges", "status": "servo/status",
        "commands": "servo/commands", "joints": "joint_states", "pose": "ground_truth/pose",
        "goal_edges": "servo/goal_edges", "goal_pose": "servo/goal_pose", "desired_edges": "servo/desired_edges",
        "desired_joints": "servo/desired_joints",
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
    """One topic's decoded fields as arrays; ``log`` and ``stamp`` in ns since epoch."""

    log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    values: dict[str, np.ndarray] = field(default_factory=dict)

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
    image_log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    image_stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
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
        if found[key] is None:
            run.notes.append(f"no {rel} ({TYPES[key]}) in the bag")
    by_name = {t.name: k for k, t in found.items() if t is not None}
    cols: dict[str, dict[str, list[Any]]] = {k: {} for k in ("status", "edges", "commands", "joints", "pose")}
    image_raw: list[tuple[int, int]] = []
    goal_pose = None
    image_topic = run.topics.get("image")

    def add(key: str, name: str, value: Any) -> None:
        cols[key].setdefault(name, []).append(value)

    for m in bag.messages(topics=list(by_name)):
        key = by_name[m.topic]
        if m.topic == image_topic:
            stamp = header_stamp_ns(m.data)
            if stamp is not None:
                image_raw.append((m.log_time, stamp))
            continue
        try:
            msg = deserialize(m.type_name, m.data)
        except DecodeError:
            run.decode_errors[m.topic] = run.decode_errors.get(m.topic, 0) + 1
            continue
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
        elif key == "goal_edges":
            run.goal_edges = _edges_array(msg)
            run.goal_edges_stamp = stamp_ns(msg.header.stamp)
            run.goal_edges_source = m.topic
        elif key == "goal_pose":
            p = msg.pose
            goal_pose = np.array([p.position.x, p.position.y, p.position.z, _yaw(p.orientation)])

    for key, c in cols.items():
        if not c:
            continue
        s = Series(np.asarray(c.pop("log"), dtype=np.int64), np.asarray(c.pop("stamp"), dtype=np.int64))
        s.values = {k: np.asarray(v) for k, v in c.items()}
        setattr(run, key, s)
    if image_raw:
        arr = np.asarray(image_raw, dtype=np.int64)
        run.image_log, run.image_stamp = arr[:, 0], arr[:, 1]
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


def _pose_at(run: RunData, stamp: int) -> np.ndarray | None:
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
            got[stamp] = image_array(deserialize(m.type_name, m.data))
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


# --- analysis -------------------------------------------------------------------------------------
def decay_window(t: np.ndarray, e: np.ndarray, servoing: np.ndarray) -> np.ndarray:
    """The cycles of the exponential phase: SERVOING, from the start until ||e|| first falls to
    max(1 % of its first value, 5 x the final noise floor (median of the last 10 %))."""
    idx = np.flatnonzero(servoing & np.isfinite(e) & (e > 0))
    if idx.size < 3:
        return idx
    floor = float(np.median(e[idx[-max(1, idx.size // 10):]]))
    stop = max(0.01 * float(e[idx[0]]), 5.0 * floor)
    below = np.flatnonzero(e[idx] <= stop)
    return idx[: below[0] + 1] if below.size else idx


def fit_decay(t: np.ndarray, e: np.ndarray) -> tuple[float, float] | None:
    """Least-squares fit of log e = a - rate t; returns (rate [1/s], log-residual RMS) or None."""
    ok = np.isfinite(e) & (e > 0)
    if ok.sum() < 3:
        return None
    tt, le = t[ok], np.log(e[ok])
    A = np.column_stack([np.ones_like(tt), -tt])
    coef, *_ = np.linalg.lstsq(A, le, rcond=None)
    resid = le - A @ coef
    return float(coef[1]), float(np.sqrt(np.mean(resid**2)))


def frame_gaps(stamps: np.ndarray) -> tuple[np.ndarray, float, int]:
    """(dt [s] between sorted stamps, nominal period [s] = median dt, missing frames).

    Missing: the frames a periodic stream of that period would have between the first and the last
    stamp, minus the stamps there are. A frame that comes late and the next one early is not a
    missing frame (see :func:`late_frames`).
    """
    if stamps.size < 2:
        return np.zeros(0), 0.0, 0
    st = np.sort(stamps)
    dt = np.diff(st) / 1e9
    period = float(np.median(dt))
    if period <= 0:
        return dt, period, 0
    expected = int(round((st[-1] - st[0]) / 1e9 / period)) + 1
    return dt, period, max(expected - int(st.size), 0)


def late_frames(dt: np.ndarray, period: float) -> int:
    """Stamp gaps longer than 1.5 periods (a frame late, or missing)."""
    return int(np.sum(dt > 1.5 * period)) if period > 0 else 0


def _stats_ms(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {}
    return {"median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max()),
            "count": int(x.size)}


def latencies(run: RunData) -> dict[str, np.ndarray]:
    """Receive-to-receive latencies [ms] from an image to its edges, status and command."""
    out: dict[str, np.ndarray] = {}
    if run.image_stamp.size == 0:
        return out
    image_rx = dict(zip(run.image_stamp.tolist(), run.image_log.tolist(), strict=True))
    for key in ("edges", "status"):
        s: Series = getattr(run, key)
        pairs = [(lg - image_rx[st]) / 1e6 for lg, st in zip(s.log.tolist(), s.stamp.tolist(), strict=True)
                 if st in image_rx]
        if pairs:
            out[key] = np.asarray(pairs)
    if len(run.commands) and len(run.edges):
        order = np.argsort(run.edges.log)
        e_log, e_stamp = run.edges.log[order], run.edges.stamp[order]
        idx = np.searchsorted(e_log, run.commands.log, side="right") - 1
        vals = [(c - image_rx[int(e_stamp[i])]) / 1e6 for c, i in zip(run.commands.log.tolist(), idx.tolist(),
                                                                       strict=True)
                if i >= 0 and int(e_stamp[i]) in image_rx]
        if vals:
            out["commands"] = np.asarray(vals)
    return out


def pose_errors(run: RunData) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(position error [mm] (N, 3), theta error [deg] (N,), reference label) of the true pose."""
    if len(run.pose) == 0:
        return None
    xyzt = run.pose.values["xyzt"]
    if run.goal is not None:
        ref, label = run.goal, f"goal ({run.goal_source})"
    else:
        ref, label = xyzt[-1], "final pose (goal unknown)"
    dp = (xyzt[:, :3] - ref[:3]) * 1e3
    dth = np.degrees(np.angle(np.exp(1j * (xyzt[:, 3] - ref[3]))))
    return dp, dth, label


def summarize(run: RunData, bag: Bag) -> dict[str, Any]:
    """The numbers of the summary table (JSON-ready)."""
    out: dict[str, Any] = {
        "bag": str(bag.path),
        "duration_s": bag.duration_ns / 1e9,
        "topics": {t.name: {"type": t.type_name, "count": t.count} for t in bag.topics.values()},
        "goal": None if run.goal is None else [*map(float, run.goal[:3]), math.degrees(float(run.goal[3]))],
        "goal_source": run.goal_source,
        "notes": list(run.notes) + list(bag.problems),
    }
    st = run.status
    if len(st):
        t = (st.stamp - run.t0) / 1e9
        e = st.values["error_norm"]
        window = decay_window(t, e, st.values["state"] == STATE_SERVOING)
        fit = fit_decay(t[window], e[window])
        below = np.nonzero(e <= 0.01 * e[0])[0] if e[0] > 0 else np.zeros(0, dtype=int)
        states, counts = np.unique(st.values["state"], return_counts=True)
        out["servo"] = {
            "cycles": len(st),
            "initial_error_norm": float(e[0]),
            "final_error_norm": float(e[-1]),
            "decay_rate_fit_per_s": None if fit is None else fit[0],
            "decay_fit_log_rms": None if fit is None else fit[1],
            "decay_fit_window_s": [float(t[window[0]]), float(t[window[-1]])] if window.size else None,
            "gain_median_per_s": float(np.median(st.values["gain"])),
            "time_to_1pct_s": float(t[below[0]] - t[0]) if below.size else None,
            "max_abs_joint_velocity_rad_s": float(np.max(np.abs(st.values["joint_velocities"]))),
            "final_edge_error_sq": [float(v) for v in st.values["edge_error_sq"][-1]],
            "states": {int(k): int(v) for k, v in zip(states, counts, strict=True)},
        }
    pe = pose_errors(run)
    if pe is not None:
        dp, dth, label = pe
        out["pose_error"] = {
            "reference": label,
            "initial_position_mm": float(np.linalg.norm(dp[0])),
            "final_position_mm": float(np.linalg.norm(dp[-1])),
            "final_xyz_mm": [float(v) for v in dp[-1]],
            "initial_theta_deg": float(dth[0]),
            "final_theta_deg": float(dth[-1]),
        }
    out["latency"] = {k: _stats_ms(v) for k, v in latencies(run).items()}
    dt, period, missing = frame_gaps(run.image_stamp)
    edges_stamps = set(run.edges.stamp.tolist())
    status_stamps = set(run.status.stamp.tolist())
    out["frames"] = {
        "images": int(run.image_stamp.size),
        "period_s": period,
        "missing_frames": missing,
        "late_frames": late_frames(dt, period),
        "images_without_edges": int(sum(1 for s in run.image_stamp.tolist() if s not in edges_stamps))
        if len(run.edges) else None,
        "edges_without_status": int(sum(1 for s in run.edges.stamp.tolist() if s not in status_stamps))
        if len(run.status) else None,
    }
    return out


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def markdown(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (quantity | value)."""
    rows: list[tuple[str, Any]] = [("bag", summary["bag"]), ("duration [s]", summary["duration_s"])]
    s = summary.get("servo")
    if s:
        rows += [
            ("servo cycles", s["cycles"]),
            ("‖e‖ initial", s["initial_error_norm"]),
            ("‖e‖ final", s["final_error_norm"]),
            ("fitted decay rate [1/s]", s["decay_rate_fit_per_s"]),
            ("gain lambda (median) [1/s]", s["gain_median_per_s"]),
            ("time to ‖e‖ <= 1 % of initial [s]", s["time_to_1pct_s"]),
            ("max abs qdot [rad/s]", s["max_abs_joint_velocity_rad_s"]),
        ]
    p = summary.get("pose_error")
    if p:
        rows += [
            ("pose error reference", p["reference"]),
            ("position error initial / final [mm]", f"{p['initial_position_mm']:.3g} / {p['final_position_mm']:.3g}"),
            ("theta error initial / final [deg]", f"{p['initial_theta_deg']:.3g} / {p['final_theta_deg']:.3g}"),
        ]
    for key, st in summary.get("latency", {}).items():
        if st:
            rows.append((f"latency image -> {key} median / p99 / max [ms]",
                         f"{st['median_ms']:.3g} / {st['p99_ms']:.3g} / {st['max_ms']:.3g}"))
    f = summary["frames"]
    rows += [("images", f["images"]), ("missing frames (count)", f["missing_frames"]),
             ("late frames (stamp gap > 1.5 periods)", f.get("late_frames")),
             ("images without edges", f["images_without_edges"]), ("edges without status", f["edges_without_status"])]
    def cell(x: Any) -> str:
        return _fmt(x).replace("|", "\\|")

    lines = ["| quantity | value |", "|---|---|"] + [f"| {cell(k)} | {cell(v)} |" for k, v in rows]
    if summary["notes"]:
        lines += ["", "Notes:"] + [f"- {n}" for n in summary["notes"]]
    return "\n".join(lines) + "\n"


# --- figures --------------------------------------------------------------------------------------
def _no_data(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def line_in_image(p: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray] | None:
    """End points of the line p . (u, v, 1) = 0 clipped to the image rectangle, or None."""
    a, b, c = (float(v) for v in p[:3])
    pts = []
    if abs(b) > 1e-12:
        for u in (0.0, float(width)):
            v = -(a * u + c) / b
            if 0.0 <= v <= height:
                pts.append((u, v))
    if abs(a) > 1e-12:
        for v in (0.0, float(height)):
            u = -(b * v + c) / a
            if 0.0 <= u <= width:
                pts.append((u, v))
    if len(pts) < 2:
        return None
    arr = np.asarray(pts)
    d = ((arr[:, None, :] - arr[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    return arr[[i, j], 0], arr[[i, j], 1]


def _segment(p: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The piece of line p between the feet of the two axis-end pixels ``ends`` (2, 2) on it."""
    n = p[:2] / np.linalg.norm(p[:2])
    c = p[2] / np.linalg.norm(p[:2])
    feet = ends - ((ends @ n) + c)[:, None] * n
    return feet[:, 0], feet[:, 1]


def _draw_edges(ax: Any, edges: np.ndarray | None, w: int, h: int, ends: np.ndarray | None = None,
                **style: Any) -> int:
    """Draw the valid edges: between the feet of the leg's axis ends when ``ends`` (4, 2, 2) is
    known (the model at the true or goal pose), else across the whole image."""
    n = 0
    if edges is None:
        return n
    for k, row in enumerate(edges):
        if row[3] < 0.5 or not np.all(np.isfinite(row[:3])) or not np.any(row[:2]):
            continue
        if ends is not None and np.all(np.isfinite(ends[k // 2])):
            seg = _segment(row[:3], ends[k // 2])
        else:
            seg = line_in_image(row[:3], w, h)
        if seg is not None:
            ax.plot(seg[0], seg[1], **style)
            n += 1
    return n


def write_figures(run: RunData, out_dir: Path) -> dict[str, str]:
    """Write every figure of :data:`FIGURES` into ``out_dir``; return name -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: dict[str, str] = {}

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths[name] = str(path)

    st = run.status
    t_st = (st.stamp - run.t0) / 1e9 if len(st) else np.zeros(0)

    # e_ij^T e_ij per edge
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(st):
        sq = st.values["edge_error_sq"]
        for k in range(min(8, sq.shape[1])):
            y = np.where(sq[:, k] > 0, sq[:, k], np.nan)
            ax.semilogy(t_st, y, label=EDGE_LABELS[k], lw=1.2)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$e_{ij}^T e_{ij}$")
        ax.set_title("Per-edge error (servo/status edge_error_sq)")
        ax.legend(ncol=4, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    else:
        _no_data(ax, "no servo/status in the bag")
    save(fig, "edge_error_sq.png")

    # ||e|| and the fitted decay
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(st):
        e = st.values["error_norm"]
        ax.semilogy(t_st, np.where(e > 0, e, np.nan), label=r"$\|e\|$", lw=1.5)
        window = decay_window(t_st, e, st.values["state"] == STATE_SERVOING)
        fit = fit_decay(t_st[window], e[window])
        if fit is not None:
            ts, es = t_st[window], e[window]
            a = np.mean(np.log(es) + fit[0] * ts)
            ax.semilogy(ts, np.exp(a - fit[0] * ts), "--", lw=2,
                        label=f"fit over {ts[0]:.2f}-{ts[-1]:.2f} s: rate {fit[0]:.3g} 1/s")
        gain = float(np.median(st.values["gain"]))
        ax.set_title(f"Error norm (gain lambda median {gain:.3g} 1/s)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$\|e\|$")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
    else:
        _no_data(ax, "no servo/status in the bag")
    save(fig, "error_norm.png")

    # joint velocities
    fig, ax = plt.subplots(figsize=(8, 4.5))
    drawn = False
    if len(st):
        qd = st.values["joint_velocities"]
        for k in range(4):
            ax.plot(t_st, qd[:, k], lw=1.3, label=f"q{k + 1} commanded")
        drawn = True
    js = run.joints
    if len(js) and np.isfinite(js.values["velocity"]).any():
        tj = (js.stamp - run.t0) / 1e9
        for k in range(4):
            ax.plot(tj, js.values["velocity"][:, k], ":", lw=1.0, label=f"q{k + 1} measured")
        drawn = True
    if drawn:
        ax.set_xlabel("time [s]")
        ax.set_ylabel("joint velocity [rad/s]")
        ax.set_title("Joint velocities")
        ax.legend(ncol=2, fontsize=8)
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "no servo/status or joint velocities in the bag")
    save(fig, "joint_velocities.png")

    # pose error
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    pe = pose_errors(run)
    if pe is not None:
        dp, dth, label = pe
        tp = (run.pose.stamp - run.t0) / 1e9
        for k, name in enumerate("xyz"):
            ax1.plot(tp, dp[:, k], lw=1.2, label=name)
        ax1.plot(tp, np.linalg.norm(dp, axis=1), "k", lw=1.5, label="|p - p*|")
        ax1.set_ylabel("position error [mm]")
        ax1.set_title(f"True pose error (ground_truth/pose) against {label}")
        ax1.legend(ncol=4, fontsize=8)
        ax1.grid(True, alpha=0.3)
        ax2.plot(tp, dth, lw=1.3)
        ax2.set_ylabel("theta error [deg]")
        ax2.set_xlabel("time [s]")
        ax2.grid(True, alpha=0.3)
    else:
        _no_data(ax1, "no ground_truth/pose in the bag")
        _no_data(ax2, "")
    save(fig, "pose_error.png")

    # latency
    fig, ax = plt.subplots(figsize=(8, 4.5))
    lat = latencies(run)
    if lat:
        for key, values in lat.items():
            label = f"image -> {key} (median {np.median(values):.3g} ms)"
            ax.plot(np.arange(values.size), values, ".", ms=2, label=label)
        ax.set_xlabel("cycle")
        ax.set_ylabel("latency [ms] (receive times in the bag)")
        ax.set_title("Latency from image receive")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "needs camera/image_raw and leg_edges / servo/status / servo/commands")
    save(fig, "latency.png")

    # frame drops
    fig, ax = plt.subplots(figsize=(8, 4.5))
    dt, period, missing = frame_gaps(run.image_stamp)
    if dt.size:
        ti = (np.sort(run.image_stamp)[1:] - run.t0) / 1e9
        ax.plot(ti, dt * 1e3, ".", ms=3)
        ax.axhline(period * 1e3, color="0.5", ls="--", label=f"period {period * 1e3:.3g} ms")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("image stamp gap [ms]")
        ax.set_title(f"Frame drops: {missing} missing frames in {run.image_stamp.size} images")
        ax.legend()
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "fewer than 2 images in the bag")
    save(fig, "frame_drops.png")

    # images with edges
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    size = next((img.shape[1::-1] for _s, img in run.images.values()), None)
    for ax, role in zip(axes, ("initial", "desired", "final"), strict=True):
        entry = run.images.get(role)
        if entry is None and size is None:
            _no_data(ax, f"no {role} image")
            continue
        if entry is not None:
            stamp, img = entry
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255)
            h, w = img.shape[:2]
            if stamp >= 0:
                pose = _pose_at(run, stamp)
                at = model_edges_at(run.params, pose) if pose is not None else None
                nd = _draw_edges(ax, run.edges_by_stamp.get(stamp), w, h, None if at is None else at[1],
                                 color="lime", lw=1.3, alpha=0.9)
                title = f"{role} (t = {(stamp - run.t0) / 1e9:.2f} s, {nd} edges detected)"
            else:
                title = f"{role} (rendered at the goal pose)"
        else:
            w, h = size
            ax.imshow(np.full((h, w), 40, dtype=np.uint8), cmap="gray", vmin=0, vmax=255)
            title = "desired (no image of the goal)"
        ng = _draw_edges(ax, run.goal_edges, w, h, run.goal_ends, color="red", lw=1.0, ls="--", alpha=0.9)
        if run.goal_edges is None:
            title += "; no desired edges"
        elif ng == 0:
            title += "; no valid desired edge"
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("green: detected edges (leg_edges); red dashed: desired edges s* "
                 f"({run.goal_edges_source or 'none'})", fontsize=9)
    save(fig, "images.png")
    return paths


@dataclass
class ReportResult:
    out_dir: Path
    figures: dict[str, str]
    summary: dict[str, Any]
    markdown_path: Path
    json_path: Path


def make_report(bag: Bag, out_dir: str | Path, goal: Sequence[float] | None = None,
                params_file: str | None = None) -> ReportResult:
    """Decode the run, write the figures, ``summary.md`` and ``summary.json`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(bag, goal, params_file)
    figures = write_figures(run, out)
    summary = summarize(run, bag)
    summary["figures"] = {k: Path(v).name for k, v in figures.items()}
    md = out / "summary.md"
    md.write_text("# Par4 run report\n\n" + markdown(summary)
                  + "\n" + "\n".join(f"![{Path(p).stem}]({Path(p).name})" for p in figures.values()) + "\n",
                  encoding="utf-8")
    js = out / "summary.json"
    js.write_text(json.dumps(summary, indent=2, default=float), encoding="utf-8")
    return ReportResult(out, figures, summary, md, js)
