"""Offline re-processing: run the vision core or the control core over a bag, without ROS, and
compare what it gives now with what was recorded (``par4 reprocess BAG --stage vision|servo``).

- ``vision``: every ``camera/image_raw`` image, with the joint state whose stamp is the closest not
  after the image's (as the vision node pairs them), goes through a :class:`VisionStage`; its 8
  edges are compared with the recorded ``leg_edges`` of the same stamp: validity agreement, angle
  between the lines [deg] and difference of their distances to the image centre [px].
- ``servo``: every recorded ``leg_edges`` with its joint state goes through a :class:`ServoStage`;
  its joint velocities, ||e|| and state are compared with the recorded ``servo/status``.

The stages are small Protocols; the defaults wrap :class:`par4_vision.tracker.Tracker` (with
:class:`par4_vision.prediction.PosePredictor`) and :class:`par4_servo.control.Controller` (goal from
``--goal``, else the last recorded ``servo/desired_edges`` (the s* the servo used, with its q* from
``servo/desired_joints``), else
``servo/goal_edges``, ``servo/goal_pose`` or the bag's ``goal`` metadata). ``--impl module:factory``
runs another implementation: ``factory(params, bag, options)`` returns an object with the stage's
``process`` method. The model (robot, camera) is the one the recorder stored in the bag
(``par4_params``), else ``--params-file``, else the packaged one.
"""

from __future__ import annotations

import importlib
import json
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from par4_bag.decode import DecodeError, decode, header_stamp_ns
from par4_bag.reader import Bag, BagMessage
from par4_bag.report_load import TOPICS, TYPES, ReportError, find_topic, image_array, load_model, parse_goal
from par4_runtime.joint_states import joints_from_msg
from par4_runtime.stamps import StampedBuffer, stamp_ns


class ReprocessError(ValueError):
    """Re-processing cannot run (missing topic, core not installed, bad option); one sentence."""


# --- the stages -----------------------------------------------------------------------------------
@dataclass
class EdgesResult:
    """8 edges, leg-major: pixel and camera normals (8, 3), valid (8,); residual [px] and
    num_samples (8,) of their fits when known (the servo's outcome monitor reads them)."""

    normal_pixel: np.ndarray
    normal_camera: np.ndarray
    valid: np.ndarray
    residual: np.ndarray | None = None
    num_samples: np.ndarray | None = None


@dataclass
class ServoResult:
    qdot: np.ndarray  # (4,) [rad/s]
    error_norm: float
    state: int


class VisionStage(Protocol):
    def process(self, image: np.ndarray, stamp_ns: int, joints: np.ndarray | None) -> EdgesResult: ...


class ServoStage(Protocol):
    def process(self, edges: EdgesResult, joints: np.ndarray | None, stamp_ns: int) -> ServoResult: ...


class TrackerStage:
    """The vision core as the vision node runs it: prediction from the joints, then the tracker."""

    def __init__(self, params: Any, bag: Bag | None = None, options: Mapping[str, Any] | None = None) -> None:
        try:
            from par4_vision.node_params import tracker_config
            from par4_vision.prediction import PosePredictor
            from par4_vision.tracker import Tracker
        except ImportError as exc:
            raise ReprocessError(f"the vision core is not installed here ({exc})") from None
        cam = params.camera
        try:
            config = tracker_config({f"tracker.{k}": v for k, v in dict(options or {}).items()})
        except (TypeError, ValueError) as exc:
            raise ReprocessError(f"tracker settings: {exc}") from None
        self.tracker = Tracker(cam.K, cam.width, cam.height, config, distortion=cam.D if cam.has_distortion else None)
        self.predictor = PosePredictor(params)

    def process(self, image: np.ndarray, stamp_ns: int, joints: np.ndarray | None) -> EdgesResult:
        prediction = None
        if joints is not None:
            try:
                prediction = self.predictor.predict(self.predictor.params.joints_from_encoders(joints))
            except ValueError:  # FGMNotConvergedError is a ValueError too
                self.predictor.last_pose = None
        e = self.tracker.track(image, prediction)
        return EdgesResult(e.normal_pixel.reshape(8, 3), e.normal_camera.reshape(8, 3), e.valid.reshape(8))


class ControllerStage:
    """The control core with a goal (see the module docstring for where the goal comes from)."""

    def __init__(self, params: Any, bag: Bag, options: Mapping[str, Any] | None = None,
                 goal: list[float] | None = None) -> None:
        try:
            from par4_servo.control import Controller
            from par4_servo.goal import GoalError, goal_from_edges, goal_from_pose
            from par4_servo.node_params import SCHEMA, outcome_config, servo_config
            from par4_servo.outcome import OutcomeMonitor
        except ImportError as exc:
            raise ReprocessError(f"the control core is not installed here ({exc})") from None
        values = {s.name: s.default for s in SCHEMA}
        unknown = sorted(set(options or {}) - set(values))
        if unknown:
            raise ReprocessError(f"unknown servo parameters {unknown}")
        values.update(options or {})
        try:
            config = servo_config(values, params)
        except ValueError as exc:
            raise ReprocessError(f"servo parameters: {exc}") from None
        self.controller = Controller(params, config)
        self.outcome = OutcomeMonitor(params, outcome_config(values))
        try:
            g, self.goal_source = self._goal(params, bag, goal, goal_from_edges, goal_from_pose)
        except (GoalError, ValueError) as exc:
            raise ReprocessError(f"goal: {exc}") from None
        self.controller.set_goal(g)
        self.outcome.reset(goal_measured=g.pose is None)  # s* from an image, or the model's (as the node)

    @staticmethod
    def _goal(params: Any, bag: Bag, goal: list[float] | None, from_edges: Callable, from_pose: Callable
              ) -> tuple[Any, str]:
        if goal is not None:
            return from_pose(params, parse_goal(goal), source="--goal"), "--goal"
        for key in ("desired_edges", "goal_edges"):
            topic = find_topic(bag, TOPICS[key], TYPES[key])
            if topic is None:
                continue
            last = None
            for m in bag.messages(topics=[topic.name]):
                last = m
            if last is not None:
                msg = decode(last)
                e = _edges(msg)
                q = _desired_joints(bag, stamp_ns(msg.header.stamp)) if key == "desired_edges" else None
                return from_edges(params, e.normal_camera.reshape(4, 2, 3), e.normal_pixel.reshape(4, 2, 3),
                                  e.valid.reshape(4, 2), q=q, source=topic.name), topic.name
        topic = find_topic(bag, TOPICS["goal_pose"], TYPES["goal_pose"])
        if topic is not None:
            for m in bag.messages(topics=[topic.name]):
                p = decode(m).pose
                th = 2.0 * math.atan2(p.orientation.z, p.orientation.w)
                return from_pose(params, np.array([p.position.x, p.position.y, p.position.z, th]),
                                 source=topic.name), topic.name
        if "goal" in bag.custom_data:
            return from_pose(params, parse_goal(bag.custom_data["goal"]), source="bag metadata"), "bag metadata"
        raise ReprocessError("no goal: give --goal X Y Z THETA_DEG (the bag has no servo/desired_edges, "
                             "servo/goal_edges, servo/goal_pose or 'goal' metadata)")

    def process(self, edges: EdgesResult, joints: np.ndarray | None, stamp_ns: int) -> ServoResult:
        from par4_servo.status import Reason, ServoState

        c = self.controller
        if joints is None:
            out = c.output(ServoState.HOLDING, [Reason.NO_JOINT_STATE])
        else:
            out = c.step(edges.normal_camera.reshape(4, 2, 3), edges.normal_pixel.reshape(4, 2, 3),
                         edges.valid.reshape(4, 2), c.params.joints_from_encoders(joints))  # as the nodes
            quality = (None, None) if edges.residual is None else (edges.residual.reshape(4, 2),
                                                                    edges.num_samples.reshape(4, 2))
            out = self.outcome.observe(stamp_ns * 1e-9, out, c, *quality)  # SETTLED / STALLED, as the node
        return ServoResult(np.asarray(out.qdot, dtype=float), float(out.error_norm), int(out.state))


def load_impl(spec: str) -> Callable[..., Any]:
    """``module:factory`` -> the factory; ReprocessError when it cannot be imported."""
    module, sep, name = spec.partition(":")
    if not sep or not module or not name:
        raise ReprocessError(f"--impl must be module:factory, not {spec!r}")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ReprocessError(f"--impl {spec}: {exc}") from None


# --- bag iteration --------------------------------------------------------------------------------
def _edges(msg: Any) -> EdgesResult:
    n_p, n_c, valid = np.zeros((8, 3)), np.zeros((8, 3)), np.zeros(8, dtype=bool)
    residual, samples = np.zeros(8), np.zeros(8, dtype=int)
    for k, e in enumerate(list(msg.edges)[:8]):
        n_p[k], n_c[k], valid[k] = e.normal_pixel, e.normal_camera, bool(e.valid)
        residual[k], samples[k] = float(e.residual), int(e.num_samples)
    return EdgesResult(n_p, n_c, valid, residual, samples)


def _desired_joints(bag: Bag, stamp: int) -> np.ndarray | None:
    """The q* the servo published with its desired edges of ``stamp`` [ns] (None if not recorded)."""
    topic = find_topic(bag, TOPICS["desired_joints"], TYPES["desired_joints"])
    if topic is None:
        return None
    for _m, js in _decoded(bag, topic.name, None):
        if stamp_ns(js.header.stamp) == stamp:
            return joints_from_msg(js)[0]
    return None


def _joint_history(bag: Bag) -> StampedBuffer:
    """The bag's joint positions by stamp (refused joint states left out, as the nodes ignore them)."""
    history = StampedBuffer(capacity=None)
    topic = find_topic(bag, TOPICS["joints"], TYPES["joints"])
    if topic is None:
        return history
    for _m, js in _decoded(bag, topic.name, None):
        q, _why = joints_from_msg(js)
        if q is not None:
            history.add(stamp_ns(js.header.stamp), q)
    return history


def _joints_at(history: StampedBuffer, stamp: int) -> np.ndarray | None:
    """The joint positions whose stamp is the closest not after ``stamp`` (as the nodes pair them)."""
    found = history.at_or_before(stamp)
    return None if found is None else found[1]


def _decoded(bag: Bag, topic: str, limit: int | None) -> Iterator[tuple[BagMessage, Any]]:
    n = 0
    for m in bag.messages(topics=[topic]):
        if limit is not None and n >= limit:
            return
        try:
            yield m, decode(m)
        except DecodeError:
            continue
        n += 1


# --- comparison -----------------------------------------------------------------------------------
def line_differences(a: np.ndarray, b: np.ndarray, centre: tuple[float, float]) -> tuple[float, float]:
    """Angle between two pixel lines [deg] (orientation ignored) and the difference of their signed
    distances to ``centre`` [px], after orienting ``b`` like ``a``."""
    na, nb = a[:2] / np.linalg.norm(a[:2]), b[:2] / np.linalg.norm(b[:2])
    sa, sb = a / np.linalg.norm(a[:2]), b / np.linalg.norm(b[:2])
    if na @ nb < 0:
        nb, sb = -nb, -sb
    angle = math.degrees(math.acos(float(np.clip(na @ nb, -1.0, 1.0))))
    u, v = centre
    return angle, float(abs((sa[0] * u + sa[1] * v + sa[2]) - (sb[0] * u + sb[1] * v + sb[2])))


@dataclass
class Comparison:
    stage: str
    frames: int = 0  # outputs computed
    matched: int = 0  # of which had a recorded counterpart
    rows: list[dict[str, Any]] = field(default_factory=list)
    overall: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        if not self.rows:
            return f"no {self.stage} output could be compared ({self.frames} computed)\n"
        keys = list(self.rows[0])
        lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for r in self.rows:
            lines.append("| " + " | ".join(_cell(r[k]) for k in keys) + " |")
        lines.append("")
        lines += [f"- {k}: {_cell(v)}" for k, v in self.overall.items()]
        lines += [f"- note: {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.stage, "frames": self.frames, "matched": self.matched, "rows": self.rows,
                "overall": self.overall, "notes": self.notes}


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _stat(values: list[float]) -> tuple[float | None, float | None]:
    return (float(np.median(values)), float(np.max(values))) if values else (None, None)


def reprocess_vision(bag: Bag, stage: VisionStage, params: Any, max_frames: int | None = None) -> Comparison:
    image_topic = find_topic(bag, TOPICS["image"], TYPES["image"])
    if image_topic is None:
        raise ReprocessError(f"the bag has no {TOPICS['image']} ({TYPES['image']}) to re-process")
    recorded: dict[int, EdgesResult] = {}
    edges_topic = find_topic(bag, TOPICS["edges"], TYPES["edges"])
    out = Comparison("vision")
    if edges_topic is not None:
        for _m, msg in _decoded(bag, edges_topic.name, None):
            recorded[stamp_ns(msg.header.stamp)] = _edges(msg)
    else:
        out.notes.append(f"no recorded {TOPICS['edges']}: nothing to compare with")
    joints = _joint_history(bag)
    centre = (params.camera.width / 2.0, params.camera.height / 2.0)
    agree = [0] * 8
    both = [0] * 8
    new_only = [0] * 8
    old_only = [0] * 8
    angles: list[list[float]] = [[] for _ in range(8)]
    dists: list[list[float]] = [[] for _ in range(8)]
    n = 0
    for m in bag.messages(topics=[image_topic.name]):
        if max_frames is not None and n >= max_frames:
            break
        stamp = header_stamp_ns(m.data)
        try:
            img = image_array(decode(m))
        except DecodeError as exc:
            out.notes.append(f"image at {stamp} skipped: {exc}")
            continue
        img = img if img.ndim == 2 else img.mean(axis=2).astype(np.uint8)
        result = stage.process(img, stamp, _joints_at(joints, stamp))
        n += 1
        old = recorded.get(stamp)
        if old is None:
            continue
        out.matched += 1
        for k in range(8):
            a, b = bool(result.valid[k]), bool(old.valid[k])
            agree[k] += a == b
            new_only[k] += a and not b
            old_only[k] += b and not a
            if a and b:
                both[k] += 1
                ang, dist = line_differences(result.normal_pixel[k], old.normal_pixel[k], centre)
                angles[k].append(ang)
                dists[k].append(dist)
    out.frames = n
    for k in range(8):
        med_a, max_a = _stat(angles[k])
        med_d, max_d = _stat(dists[k])
        out.rows.append({"edge": f"e{k // 2 + 1}{k % 2 + 1}", "both valid": both[k],
                         "validity agrees [%]": 100.0 * agree[k] / out.matched if out.matched else None,
                         "valid now only": new_only[k], "valid then only": old_only[k],
                         "angle median [deg]": med_a, "angle max [deg]": max_a,
                         "offset median [px]": med_d, "offset max [px]": max_d})
    all_a = [a for row in angles for a in row]
    all_d = [d for row in dists for d in row]
    out.overall = {"images processed": n, "with recorded edges": out.matched,
                   "angle max [deg]": _stat(all_a)[1], "offset max [px]": _stat(all_d)[1]}
    return out


def reprocess_servo(bag: Bag, stage: ServoStage, max_frames: int | None = None) -> Comparison:
    edges_topic = find_topic(bag, TOPICS["edges"], TYPES["edges"])
    if edges_topic is None:
        raise ReprocessError(f"the bag has no {TOPICS['edges']} ({TYPES['edges']}) to re-process")
    out = Comparison("servo")
    recorded: dict[int, ServoResult] = {}
    status_topic = find_topic(bag, TOPICS["status"], TYPES["status"])
    if status_topic is not None:
        for _m, msg in _decoded(bag, status_topic.name, None):
            recorded[stamp_ns(msg.header.stamp)] = ServoResult(np.asarray(msg.joint_velocities, dtype=float),
                                                       float(msg.error_norm), int(msg.state))
    else:
        out.notes.append(f"no recorded {TOPICS['status']}: nothing to compare with")
    joints = _joint_history(bag)
    dq: list[np.ndarray] = []
    de: list[float] = []
    rel_e: list[float] = []
    same_state = 0
    n = 0
    for _m, msg in _decoded(bag, edges_topic.name, max_frames):
        stamp = stamp_ns(msg.header.stamp)
        result = stage.process(_edges(msg), _joints_at(joints, stamp), stamp)
        n += 1
        old = recorded.get(stamp)
        if old is None:
            continue
        out.matched += 1
        dq.append(np.abs(result.qdot - old.qdot))
        de.append(abs(result.error_norm - old.error_norm))
        if old.error_norm > 0:
            rel_e.append(abs(result.error_norm - old.error_norm) / old.error_norm)
        same_state += result.state == old.state
    out.frames = n
    if dq:
        d = np.asarray(dq)
        for k in range(4):
            out.rows.append({"joint": f"q{k + 1}", "abs dqdot median [rad/s]": float(np.median(d[:, k])),
                             "abs dqdot max [rad/s]": float(d[:, k].max())})
    identical = sum(int(d.max() <= 1e-9) for d in dq)  # the same pairing and goal give the same command
    out.overall = {"cycles computed": n, "with recorded status": out.matched,
                   "state agrees [%]": 100.0 * same_state / out.matched if out.matched else None,
                   "same command (1e-9 rad/s) [%]": 100.0 * identical / out.matched if out.matched else None,
                   "abs(‖e‖ now - ‖e‖ then) max": _stat(de)[1],
                   "relative ‖e‖ difference max": _stat(rel_e)[1]}
    return out


def run(bag: Bag, stage_name: str, *, params_file: str | None = None, impl: str | None = None,
        options: Mapping[str, Any] | None = None, goal: list[float] | None = None,
        max_frames: int | None = None) -> Comparison:
    """Build the stage (default or ``impl``) and compare it with the recording."""
    try:
        params = load_model(bag, params_file)
    except ReportError as exc:
        raise ReprocessError(str(exc)) from None
    if params is None:
        raise ReprocessError("par4_description is not installed: no robot/camera model")
    if stage_name == "vision":
        stage = load_impl(impl)(params, bag, dict(options or {})) if impl else TrackerStage(params, bag, options)
        return reprocess_vision(bag, stage, params, max_frames)
    if stage_name == "servo":
        stage = load_impl(impl)(params, bag, dict(options or {})) if impl else ControllerStage(
            params, bag, options, goal)
        result = reprocess_servo(bag, stage, max_frames)
        if isinstance(stage, ControllerStage):
            result.notes.append(f"goal from {stage.goal_source}")
        return result
    raise ReprocessError(f"stage must be 'vision' or 'servo', not {stage_name!r}")


def write_outputs(result: Comparison, out_dir: Path) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / f"reprocess_{result.stage}.md"
    md.write_text(f"# Re-processing: {result.stage}\n\n" + result.markdown(), encoding="utf-8")
    js = out_dir / f"reprocess_{result.stage}.json"
    js.write_text(json.dumps(result.to_dict(), indent=2), encoding="utf-8")
    return md, js
