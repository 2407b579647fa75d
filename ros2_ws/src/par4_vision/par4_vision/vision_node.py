"""The vision node (thin): images, camera_info and joint states in, the 8 leg edges out.

Every image is answered with exactly one ``leg_edges`` message whose header is the image's
header (lockstep protocol, docs/architecture.md), even when every edge is invalid: a bad
image (encoding, size), no camera_info yet (after ``camera_info_timeout``), a failed prediction.
The prediction uses the joint state whose stamp is the closest not after the image stamp, and
the forward geometric model warm-started at the previous pose (vision side only). The algorithm
is :class:`par4_vision.tracker.Tracker`; the parameter schema is :mod:`par4_vision.node_params`.
One module of about 400 lines: one node class whose callbacks (parameters, joint states,
camera_info, images) share its state.
"""

from __future__ import annotations

import contextlib
import struct
import sys
import time
from collections import deque
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState

from par4_description import names
from par4_description.geometry import FGMNotConvergedError
from par4_description.params import ParamError
from par4_interfaces.msg import LegEdges
from par4_runtime.age_gate import AgeGate
from par4_runtime.image_cdr import ImageCdrError
from par4_runtime.joint_states import JointStateCdr, JointStateCdrError, read_joint_state
from par4_runtime.node_params import declare_model_parameters
from par4_runtime.param_guard import unset_or_locked
from par4_runtime.ros_main import declare_realtime_priority, run_node
from par4_runtime.ros_spin import take_on_demand, take_queued
from par4_runtime.sequence import SequenceGaps
from par4_runtime.stamps import StampedBuffer, stamp_ns

from .draw import draw_edges
from .edges import EdgeSet, EdgeStatus
from .messages import (
    CdrImageMsg,
    bgr8_msg,
    camera_from_msg,
    distortion_from_msg,
    edges_to_cdr,
    image_from_msg,
    image_msg_from_cdr,
)
from .node_params import TRACKER_PREFIX, all_specs, tracker_config, validate
from .prediction import PosePredictor, Prediction
from .tracker import Tracker


class VisionNode(Node):
    """Leg-edge detection and tracking of Par4 (seed Sec. III; model.md conventions)."""

    def __init__(self) -> None:
        super().__init__("vision_node")
        # --- parameters ---
        self.model = declare_model_parameters(self)
        declare_realtime_priority(self)
        self.values: dict[str, Any] = {}
        for spec in all_specs():
            desc = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
            try:
                self.values[spec.name] = self.declare_parameter(spec.name, spec.default, desc).value
            except Exception as exc:  # rclpy's InvalidParameterTypeException, e.g. 20 given for a double
                raise ParamError(spec.name, f"invalid value ({exc})") from None
        err = validate(self.values)
        if err:
            key, _, text = err.partition(": ")
            raise ParamError(key, text or err)
        cam = self.model.camera
        self.tracker = Tracker(
            cam.K,
            cam.width,
            cam.height,
            tracker_config(self.values),
            diagnostics=self.values["debug_samples"],
            distortion=cam.D if cam.has_distortion else None,
        )
        self.predictor = PosePredictor(self.model)
        self.joints = StampedBuffer(capacity=200)
        self._image_stamps: tuple[int | None, int] = (None, 0)  # last image stamp, last period [ns]
        self.camera: tuple[np.ndarray, int, int, np.ndarray] | None = None  # K, width, height, D
        self.pending: deque[tuple[float, Image | CdrImageMsg]] = deque()  # images waiting for the first camera_info
        self._last_log: dict[str, float] = {}
        self.frames = 0
        self.frames_all_invalid = 0
        self.images_lost = SequenceGaps()  # images the middleware never handed over (queue overflow)
        self.images_skipped = 0  # images older than max_image_age when taken (not answered)
        self.images_superseded = 0  # images skipped for a newer one (queue_policy newest)
        self._joint_reader = JointStateCdr()
        self._camera_info_key: bytes | None = None  # camera_info bytes after the stamp, last decoded
        self._camera_info_why = ""  # why that one was refused ("" accepted)
        self._taken: tuple[int | None, int] = (None, 0)  # stamp of the last image taken, the last period [ns]
        self._age_gate = AgeGate()  # its bounds are read from the parameters at each image
        self.track_time = 0.0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # --- QoS: reliable on the loop topics (lockstep protocol); images: image_queue_depth of them
        # (lockstep has one in flight; realtime answers each frame of a burst after a stall) ---
        depth = int(self.values["qos_depth"])
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth)
        qos_image = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                               depth=int(self.values["image_queue_depth"]))
        if self.values["image_qos"] == "sensor_data":  # a best-effort camera driver (qos_profile_sensor_data)
            qos_image.reliability = ReliabilityPolicy.BEST_EFFORT
        qos_joints = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)
        # --- publishers, subscriptions, timer ---
        self.pub_edges = self.create_publisher(LegEdges, names.LEG_EDGES, qos)
        self.pub_debug = self.create_publisher(Image, names.VISION_DEBUG_IMAGE, QoSProfile(depth=2))
        # raw, the three: rclpy's conversions cost more than the node's use of the messages (joint
        # states at twice the camera rate: stamp and positions read in place; camera_info decoded
        # only when its bytes change; the image's pixels read in place, its conversion costs more
        # than the tracking)
        self.sub_joints = self.create_subscription(JointState, names.JOINT_STATES, self._on_joints_cdr, qos_joints,
                                                   raw=True)
        self.sub_camera_info = self.create_subscription(CameraInfo, names.CAMERA_INFO, self._on_camera_info_cdr, qos,
                                                        raw=True)
        self.sub_image = self.create_subscription(Image, names.IMAGE, self._on_image_cdr, qos_image, raw=True)
        # queue_policy newest takes the joint states and camera_info waiting when an image comes: no
        # wake-up for each (joint states come at twice the camera rate, camera_info with every image;
        # being woken for one costs more than reading it)
        self._take_on_demand(self.values["queue_policy"] == "newest")
        self.create_timer(0.02, self._expire_pending)
        self.create_timer(1.0, self._count_image_publishers)
        self.get_logger().info(
            f"par4 vision: camera {cam.width} x {cam.height}, {self.tracker.config.samples_per_edge} sites per edge, "
            f"debug image {'on' if self.values['debug_image'] else 'off'}"
        )

    # -- parameters ---------------------------------------------------------------------------
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        refused = unset_or_locked(parameters)  # NOT_SET: rclpy would undeclare the parameter
        if refused is not None:
            return SetParametersResult(successful=False, reason=refused)
        new = dict(self.values)
        for p in parameters:
            if p.name not in self.values:  # params_file and the model's keys
                return SetParametersResult(successful=False, reason=f"{p.name}: the model is read at start only")
            new[p.name] = p.value
        err = validate(new)
        if err:
            return SetParametersResult(successful=False, reason=err)
        changed = {k for k in new if new[k] != self.values.get(k)}
        self.values = new
        if any(k.startswith(TRACKER_PREFIX) for k in changed):
            self.tracker.set_config(tracker_config(new))
        self.tracker.diagnostics = bool(new["debug_samples"])
        self._take_on_demand(new["queue_policy"] == "newest")
        return SetParametersResult(successful=True)

    def _take_on_demand(self, on: bool) -> None:
        take_on_demand(self.sub_joints, on)
        take_on_demand(self.sub_camera_info, on)

    # -- logging ------------------------------------------------------------------------------
    def _warn(self, key: str, text: str) -> None:
        """Warn at most once per ``log_throttle`` seconds per kind of problem."""
        now = time.monotonic()
        if now - self._last_log.get(key, -1e9) >= float(self.values["log_throttle"]):
            self._last_log[key] = now
            self.get_logger().warn(text)

    # -- inputs -------------------------------------------------------------------------------
    def _on_joints_cdr(self, data: bytes) -> None:
        try:
            t, q, why = read_joint_state(self._joint_reader, data)
        except JointStateCdrError as exc:
            self._warn("joints", f"ignoring a joint state that does not decode ({exc})")
            return
        if q is None:
            self._warn("joints", f"ignoring a joint state: {why}")
            return
        self._on_joints(t, q)

    def _on_joints(self, t: int, q: np.ndarray) -> None:
        q = self.model.joints_from_encoders(q)  # encoder readings -> joint angles (joint_offsets_deg)
        newest = len(self.joints) == 0 or t > self.joints.newest_stamp()
        self.joints.add(t, q)
        if newest and self._frame_due(t):
            # The image of this stamp usually follows within a millisecond: predict now, off its
            # path (PosePredictor keeps the last prediction; a failure is reported with the image).
            with contextlib.suppress(FGMNotConvergedError, ValueError):
                self.predictor.predict(q)

    def _frame_due(self, t_ns: int) -> bool:
        """Whether a joint state stamped ``t_ns`` is likely the next image's (three quarters of the
        last image period or more after the last image): joint states come faster than images."""
        last, period = self._image_stamps
        return self.camera is not None and last is not None and period > 0 and t_ns - last >= 0.75 * period

    def _on_camera_info_cdr(self, data: bytes) -> None:
        # A camera's calibration rarely changes: decoded (rclpy) only when the bytes after the stamp
        # differ from the last ones; the same bytes get the same answer.
        key = bytes(memoryview(data)[12:])
        if key != self._camera_info_key:
            try:
                msg = deserialize_message(data, CameraInfo)
            except Exception as exc:
                self._warn("camera_info", f"ignoring a camera_info that does not decode ({type(exc).__name__})")
                return
            self._camera_info_key = key
            self._camera_info_why = self._on_camera_info(msg)
        elif self._camera_info_why:
            self._warn("camera_info", f"ignoring camera_info: {self._camera_info_why}")
        if self._camera_info_why:
            return
        while self.pending:
            self._process(self.pending.popleft()[1])

    def _on_camera_info(self, msg: CameraInfo) -> str:
        """Take a new camera_info; -> why it is refused ("" taken)."""
        cam, why = camera_from_msg(msg)
        if cam is None:
            self._warn("camera_info", f"ignoring camera_info: {why}")
            return why
        if why:
            self._warn("camera_info_note", why)
        D, why = distortion_from_msg(msg)
        if D is None:
            self._warn("camera_info", f"ignoring camera_info: {why}")
            return why
        K, w, h = cam
        cam = (K, w, h, D)
        if self.camera is None or not (
            np.array_equal(K, self.camera[0]) and (w, h) == self.camera[1:3] and np.array_equal(D, self.camera[3])
        ):
            try:
                self.tracker.set_camera(K, w, h, D)
            except ValueError as exc:
                self._warn("camera_info", f"ignoring camera_info: {exc}")
                return str(exc)
            model = self.model.camera
            if (not np.allclose(K, model.K) or (w, h) != (model.width, model.height)
                    or not np.allclose(D, model.D)):  # fmt: skip
                self._warn(
                    "camera_mismatch",
                    "camera_info differs from the parameter file's camera; the prediction uses the file, "
                    "the edges' camera normals and the lens distortion use camera_info",
                )
            self.camera = cam
        return ""

    def _count_image_publishers(self) -> None:
        self.images_lost.publishers = self.count_publishers(names.IMAGE)

    def _on_image_cdr(self, data: bytes, info: dict | None) -> None:  # no default: rclpy passes the info
        self._count_lost(info)
        if self.values["queue_policy"] == "newest":
            # Realtime: the newest image waiting is answered, those it replaces are counted; then the
            # camera info waiting.
            replaced = 0
            for newer, newer_info in take_queued(self.sub_image):
                self._count_lost(newer_info)
                self._note_period(data)
                data, replaced = newer, replaced + 1
            if replaced:
                self.images_superseded += replaced
                self._warn("image_newer", f"skipping {replaced} images for a newer one: the vision is behind the "
                                          f"camera ({self.images_superseded} in all)")
            for info_bytes, _ in take_queued(self.sub_camera_info):
                self._on_camera_info_cdr(info_bytes)
        # Every joint state waiting, so that the prediction has the one of the image's stamp (under
        # 'every' too: the spinner takes one message per subscription and wake-up, and behind a
        # backlog the faster joint states fall behind the images).
        for js, _ in take_queued(self.sub_joints):
            self._on_joints_cdr(js)
        self._note_period(data)
        try:
            msg: Image | CdrImageMsg = image_msg_from_cdr(data)
        except ImageCdrError as exc:  # not expected from a ROS publisher: let rclpy try to read it
            try:
                msg = deserialize_message(data, Image)
            except Exception:
                self._warn("image_cdr", f"dropping an image message that does not decode ({exc})")
                return
        self._on_image(msg)

    def _note_period(self, data: bytes) -> None:
        """The camera period from the stamps of consecutive images taken (for max_image_age_periods)."""
        if len(data) < 12 or data[1] != 1:  # not little-endian CDR: no period (the age bound in seconds applies)
            return
        sec, nsec = _STAMP.unpack_from(data, 4)
        t, (last, period) = sec * 1_000_000_000 + nsec, self._taken
        if last is not None and 0 < t - last <= 1_000_000_000:
            period = t - last
        self._taken = (t, period)

    def _count_lost(self, info: dict | None) -> None:
        lost = self.images_lost.update_info(info)
        if lost:
            self._warn(
                "images_lost",
                f"{lost} images lost before the vision ({self.images_lost.lost} in all; publisher sequence gaps): "
                f"the node did not take them before its queue (image_queue_depth "
                f"{self.values['image_queue_depth']}) overflowed",
            )

    def _too_old(self, msg: Image | CdrImageMsg) -> bool:
        """Realtime: whether the image is older than its bound (par4_runtime.age_gate; then skipped and counted)."""
        gate = self._age_gate
        gate.max_age = float(self.values["max_image_age"])
        gate.max_periods = float(self.values["max_image_age_periods"])
        if gate.max_age <= 0.0 and gate.max_periods <= 0.0:
            return False
        age = (self.get_clock().now().nanoseconds - stamp_ns(msg.header.stamp)) * 1e-9
        if not gate.too_old(age, self._taken[1] * 1e-9):
            return False
        self.images_skipped += 1
        self._warn("image_age", f"skipping images older than max_image_age, or max_image_age_periods beyond the "
                                f"freshest images ({1e3 * gate.limit:.1f} ms; the freshest {1e3 * gate.floor:.1f} "
                                f"ms, this one {1e3 * age:.1f} ms): the vision is behind the camera "
                                f"({self.images_skipped} in all)")
        return True

    def _on_image(self, msg: Image | CdrImageMsg) -> None:
        if self._too_old(msg):
            return
        if self.camera is None:
            self.pending.append((time.monotonic(), msg))
            return
        self._process(msg)

    def _expire_pending(self) -> None:
        limit = float(self.values["camera_info_timeout"])
        now = time.monotonic()
        while self.pending and (self.camera is None and now - self.pending[0][0] >= limit):
            msg = self.pending.popleft()[1]
            self._warn("no_camera_info", f"no camera_info received on {names.CAMERA_INFO}: edges published invalid")
            self._publish(EdgeSet.invalid(EdgeStatus.BAD_IMAGE), msg, None)

    # -- processing ---------------------------------------------------------------------------
    def _prediction(self, stamp: int) -> Prediction | None:
        found = self.joints.at_or_before(stamp)
        if found is None:
            self._warn("no_joints", f"no joint state at or before the image stamp on {names.JOINT_STATES}")
            return None
        t, q = found
        age = (stamp - t) * 1e-9
        if age > float(self.values["max_joint_state_age"]):
            self._warn("old_joints", f"latest joint state is {age:.3f} s older than the image: no prediction")
            return None
        try:
            return self.predictor.predict(q)
        except (FGMNotConvergedError, ValueError) as exc:
            self._warn("fgm", f"no prediction at q = {np.round(np.degrees(q), 3).tolist()} deg: {exc}")
            self.predictor.last_pose = None
            return None

    def _process(self, msg: Image | CdrImageMsg) -> None:
        t0 = time.perf_counter()
        try:
            img, why = image_from_msg(msg)
        except Exception as exc:  # a malformed message must not kill the node
            img, why = None, f"unreadable image message ({type(exc).__name__}: {exc})"
        if img is None:
            self._warn("image:" + " ".join(why.split()[:2]), f"bad image: {why}; edges published invalid")
            self.tracker.reset()
            self._publish(EdgeSet.invalid(EdgeStatus.BAD_IMAGE), msg, None)
            return
        if img.shape != (self.tracker.height, self.tracker.width):
            self._warn(
                "image_size",
                f"image is {img.shape[1]} x {img.shape[0]}, camera_info says {self.tracker.width} x "
                f"{self.tracker.height}: edges published invalid",
            )
            self.tracker.reset()
            self._publish(EdgeSet.invalid(EdgeStatus.BAD_IMAGE), msg, None)
            return
        t_img = stamp_ns(msg.header.stamp)
        last = self._image_stamps[0]
        if last is None or t_img > last:
            self._image_stamps = (t_img, t_img - last if last is not None else 0)
        try:
            edges = self.tracker.track(img, self._prediction(t_img))
        except Exception as exc:  # the node never dies on input: answer invalid and say why
            self._warn("tracker", f"tracker failed ({type(exc).__name__}: {exc}): edges published invalid")
            self.tracker.reset()
            edges = EdgeSet.invalid(EdgeStatus.BAD_IMAGE)
        self.track_time += time.perf_counter() - t0
        if not edges.valid.any():
            self._warn("all_invalid", f"no valid edge in the image ({EdgeStatus(int(edges.status.max())).text})")
        self._publish(edges, msg, img)

    def _publish(self, edges: EdgeSet, msg: Image | CdrImageMsg, img: np.ndarray | None) -> None:
        self.pub_edges.publish(edges_to_cdr(edges, msg.header))  # the LegEdges message's CDR bytes
        self.frames += 1
        self.frames_all_invalid += int(not edges.valid.any())
        if self.values["debug_image"] and img is not None:
            try:
                grey = img if img.dtype == np.uint8 else np.clip(img / 256.0, 0, 255).astype(np.uint8)
                drawn = draw_edges(grey, edges, samples=self.values["debug_samples"])
                self.pub_debug.publish(bgr8_msg(drawn, msg.header))
            except Exception as exc:  # the debug image is optional: never let it cost an answer
                self._warn("debug_image", f"debug image not published ({type(exc).__name__}: {exc})")


_STAMP = struct.Struct("<iI")  # header.stamp after the encapsulation header (little-endian, as ROS writes it)


def _print_counts(node: VisionNode) -> None:
    if node.frames:
        print(
            f"[par4_vision] answered {node.frames} images ({node.frames_all_invalid} with no valid edge), "
            f"{1e3 * node.track_time / node.frames:.3f} ms per image, {node.images_lost.lost} images lost "
            f"before the vision (sequence gaps), {node.images_skipped} skipped as older than max_image_age, "
            f"{node.images_superseded} skipped for a newer image",
            file=sys.stderr,
        )


def main(args: list[str] | None = None) -> int:
    return run_node(VisionNode, args, "vision_node", on_exit=_print_counts)


if __name__ == "__main__":
    sys.exit(main())
