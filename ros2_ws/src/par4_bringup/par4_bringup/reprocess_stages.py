"""The stages of offline re-processing (:mod:`par4_bringup.reprocess`) and the bag reading they share:
the vision core (tracker with pose prediction) and the control core (controller with the outcome
monitor) as the nodes run them, ``--impl module:factory`` for another implementation, and the
recorded edges, joint states and goal decoded from the bag."""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from par4_bag.decode import DecodeError, decode
from par4_bag.reader import Bag, BagMessage
from par4_bag.report_load import TOPICS, TYPES, find_topic, parse_goal
from par4_runtime.joint_states import joints_from_msg
from par4_runtime.stamps import StampedBuffer, stamp_ns


class ReprocessError(ValueError):
    """Re-processing cannot run (missing topic, core not installed, bad option); one sentence."""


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
                e = edges_of(msg)
                q = desired_joints(bag, stamp_ns(msg.header.stamp)) if key == "desired_edges" else None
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
            quality = (None, None) if edges.residual is None else (edges.residual.reshape(4, 2),
                                                                    edges.num_samples.reshape(4, 2))
            out = c.step(edges.normal_camera.reshape(4, 2, 3), edges.normal_pixel.reshape(4, 2, 3),
                         edges.valid.reshape(4, 2), c.params.joints_from_encoders(joints), *quality)  # as the nodes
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


# --- the bag ----------------------------------------------------------------------------------------
def edges_of(msg: Any) -> EdgesResult:
    n_p, n_c, valid = np.zeros((8, 3)), np.zeros((8, 3)), np.zeros(8, dtype=bool)
    residual, samples = np.zeros(8), np.zeros(8, dtype=int)
    for k, e in enumerate(list(msg.edges)[:8]):
        n_p[k], n_c[k], valid[k] = e.normal_pixel, e.normal_camera, bool(e.valid)
        residual[k], samples[k] = float(e.residual), int(e.num_samples)
    return EdgesResult(n_p, n_c, valid, residual, samples)


def desired_joints(bag: Bag, stamp: int) -> np.ndarray | None:
    """The q* the servo published with its desired edges of ``stamp`` [ns] (None if not recorded)."""
    topic = find_topic(bag, TOPICS["desired_joints"], TYPES["desired_joints"])
    if topic is None:
        return None
    for _m, js in decoded_messages(bag, topic.name, None):
        if stamp_ns(js.header.stamp) == stamp:
            return joints_from_msg(js)[0]
    return None


def joint_history(bag: Bag) -> StampedBuffer:
    """The bag's joint positions by stamp (refused joint states left out, as the nodes ignore them)."""
    history = StampedBuffer(capacity=None)
    topic = find_topic(bag, TOPICS["joints"], TYPES["joints"])
    if topic is None:
        return history
    for _m, js in decoded_messages(bag, topic.name, None):
        q, _why = joints_from_msg(js)
        if q is not None:
            history.add(stamp_ns(js.header.stamp), q)
    return history


def joints_at(history: StampedBuffer, stamp: int) -> np.ndarray | None:
    """The joint positions whose stamp is the closest not after ``stamp`` (as the nodes pair them)."""
    found = history.at_or_before(stamp)
    return None if found is None else found[1]


def decoded_messages(bag: Bag, topic: str, limit: int | None) -> Iterator[tuple[BagMessage, Any]]:
    n = 0
    for m in bag.messages(topics=[topic]):
        if limit is not None and n >= limit:
            return
        try:
            yield m, decode(m)
        except DecodeError:
            continue
        n += 1
