"""The vision node as a process: rendered images + camera_info + joint states in, leg_edges out.

One node for the module (about 2 s to start); the tests run in file order, the first one before
any camera_info is published.
"""

from __future__ import annotations

import array
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, JointState

from par4_description import names
from par4_interfaces.msg import LegEdges
from par4_runtime.processes import NodeProcess, find_executable, ros_args
from par4_runtime.ros_env import ros_env
from par4_vision.edges import segment_line_error

pytestmark = pytest.mark.ros


class Harness:
    """Publishes like the simulator (joint state, then image and camera_info, same stamp); collects answers."""

    def __init__(self, params) -> None:
        self.params = params
        self.node = Node("vision_tester")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = self.node.create_publisher(Image, names.IMAGE, qos)
        self.pub_info = self.node.create_publisher(CameraInfo, names.CAMERA_INFO, qos)
        self.pub_joints = self.node.create_publisher(JointState, names.JOINT_STATES, qos)
        self.edges: list[LegEdges] = []
        self.debug: list[Image] = []
        self.node.create_subscription(LegEdges, names.LEG_EDGES, self.edges.append, qos)
        self.node.create_subscription(Image, names.VISION_DEBUG_IMAGE, self.debug.append, QoSProfile(depth=10))
        self.t = 1_700_000_000 * 1_000_000_000

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def spin_until(self, pred, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.01)
        return bool(pred())

    @staticmethod
    def stamp(ns: int) -> Time:
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def camera_info(self, t_ns: int) -> None:
        cam = self.params.camera
        msg = CameraInfo(width=cam.width, height=cam.height, distortion_model="plumb_bob", d=[0.0] * 5)
        msg.k = [float(v) for v in np.asarray(cam.K).ravel()]
        msg.header.stamp = self.stamp(t_ns)
        msg.header.frame_id = names.CAMERA_FRAME
        self.pub_info.publish(msg)

    def joints(self, q, t_ns: int) -> None:
        js = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in q])
        js.header.stamp = self.stamp(t_ns)
        self.pub_joints.publish(js)

    def image(self, pixels: np.ndarray, t_ns: int, encoding: str = "mono8", step: int | None = None) -> None:
        h, w = pixels.shape[:2]
        msg = Image(height=h, width=w, encoding=encoding, is_bigendian=0)
        msg.step = step if step is not None else pixels.strides[0]
        msg.data = array.array("B", pixels.tobytes())
        msg.header.stamp = self.stamp(t_ns)
        msg.header.frame_id = names.CAMERA_FRAME
        self.pub_image.publish(msg)

    def answer(self, t_ns: int, timeout: float = 10.0) -> LegEdges:
        stamp = self.stamp(t_ns)
        assert self.spin_until(lambda: any(e.header.stamp == stamp for e in self.edges), timeout), "no answer"
        self.spin(0.05)
        found = [e for e in self.edges if e.header.stamp == stamp]
        assert len(found) == 1, "exactly one leg_edges message per image"
        return found[0]

    def frame(self, frame, with_info: bool = True, q=None) -> LegEdges:
        """One simulator frame: joint state (t), image and camera_info (t); -> the answer."""
        self.t += 20_000_000
        self.joints(frame.q if q is None else q, self.t)
        self.spin(0.02)  # two topics have no mutual order: let the joint state arrive first
        self.image(frame.res.image, self.t)
        if with_info:
            self.camera_info(self.t)
        return self.answer(self.t)


def _arrays(msg: LegEdges):
    assert [(e.leg, e.edge) for e in msg.edges] == [(i, j) for i in range(1, 5) for j in (1, 2)]
    n_p = np.array([e.normal_pixel for e in msg.edges]).reshape(4, 2, 3)
    n_c = np.array([e.normal_camera for e in msg.edges]).reshape(4, 2, 3)
    valid = np.array([e.valid for e in msg.edges]).reshape(4, 2)
    for a in (n_p, n_c, np.array([e.residual for e in msg.edges])):
        assert np.all(np.isfinite(a))
    assert np.all(n_p[~valid] == 0.0) and np.all(n_c[~valid] == 0.0)
    return n_p, n_c, valid


@pytest.fixture(scope="module")
def harness(params, tmp_path_factory):
    rclpy.init()
    log_dir = tmp_path_factory.mktemp("vision")
    argv = [find_executable("vision_node"), *ros_args({"debug_image": True, "camera_info_timeout": 0.3})]
    proc = NodeProcess("vision", argv, env=ros_env(), log_dir=log_dir).start()
    h = Harness(params)
    try:
        ok = h.spin_until(
            lambda: (
                h.pub_image.get_subscription_count() > 0
                and h.pub_info.get_subscription_count() > 0
                and h.pub_joints.get_subscription_count() > 0
                and h.node.count_publishers(names.LEG_EDGES) > 0
            ),
            20.0,
        )
        assert ok, proc.log_text()
        h.spin(0.3)
        h.proc = proc
        yield h
    finally:
        h.node.destroy_node()
        rclpy.try_shutdown()
        code = proc.stop()
        assert code == 0, proc.log_text()


def test_an_image_without_camera_info_is_answered_invalid(harness, scene, params):
    f = scene.frame(params.start_pose)
    msg = harness.frame(f, with_info=False)
    _, _, valid = _arrays(msg)
    assert not valid.any() and msg.header.frame_id == names.CAMERA_FRAME
    assert "no camera_info" in harness.proc.log_text()


def test_rendered_frames_give_the_true_edges(harness, scene, params):
    start, goal = np.asarray(params.start_pose), np.asarray(params.scenarios["general"])
    for s in np.linspace(0.0, 1.0, 8):
        f = scene.frame(start + s * (goal - start), noise=True)
        msg = harness.frame(f)
        n_p, n_c, valid = _arrays(msg)
        assert valid.all()
        for i in range(4):
            for j in range(2):
                rms, _ = segment_line_error(n_p[i, j], f.res.segments[i, j])
                assert rms < 0.3
                assert n_c[i, j] @ f.res.edges_camera[i, j] > 0.99995  # orientation and label
        e = msg.edges[0]
        assert e.num_samples >= 16 and 0.0 < e.residual < 0.5
    # The debug image: bgr8, the image's header.
    assert harness.spin_until(lambda: any(d.header.stamp == msg.header.stamp for d in harness.debug), 5.0)
    d = next(d for d in harness.debug if d.header.stamp == msg.header.stamp)
    assert d.encoding == "bgr8" and (d.width, d.height) == (640, 480) and len(d.data) == 640 * 480 * 3


def test_uses_the_joint_state_closest_not_after_the_image(harness, scene, params):
    f = scene.frame(params.scenarios["rotation"], noise=True)
    harness.frame(f)  # tracking
    harness.t += 20_000_000
    wrong = f.q + np.radians(8.0)  # a pose whose legs are far from the image's
    harness.joints(wrong, harness.t - 10_000_000)  # older than the right one: ignored
    harness.joints(f.q, harness.t - 1_000_000)
    harness.joints(wrong, harness.t + 1_000_000)  # after the image: ignored
    harness.spin(0.05)
    harness.image(f.res.image, harness.t)
    harness.camera_info(harness.t)
    _, _, valid = _arrays(harness.answer(harness.t))
    assert valid.all()


@pytest.mark.parametrize("kind", ["encoding", "size", "black", "short"])
def test_bad_images_are_answered_invalid_then_recovered(harness, scene, params, kind):
    f = scene.frame(params.start_pose, noise=True)
    harness.t += 20_000_000
    harness.joints(f.q, harness.t)
    harness.spin(0.02)
    if kind == "encoding":
        harness.image(f.res.image.astype(np.float32), harness.t, encoding="32FC1")
    elif kind == "size":
        harness.image(f.res.image[:400], harness.t)
    elif kind == "black":
        harness.image(np.zeros_like(f.res.image), harness.t)
    else:  # fewer bytes than step x height says
        harness.image(f.res.image[:, :320].copy(), harness.t, step=640)
    harness.camera_info(harness.t)
    _, _, valid = _arrays(harness.answer(harness.t))
    assert not valid.any()
    _, _, valid = _arrays(harness.frame(f))
    assert valid.all()
    log = harness.proc.log_text()
    assert {
        "encoding": "unsupported image encoding",
        "size": "image is 640 x 400",
        "black": "no valid edge",
        "short": "image data has",
    }[kind] in log


def test_bytes_that_are_no_image_are_dropped_with_a_warning(harness, scene, params):
    harness.pub_image.publish(b"\x00\x01\x00\x00not an image")  # raw bytes on the image topic
    harness.spin(0.2)
    assert "does not decode" in harness.proc.log_text()
    _, _, valid = _arrays(harness.frame(scene.frame(params.start_pose, noise=True)))  # still answering
    assert valid.all()


def _set_params(harness, **kw):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = harness.node.create_client(SetParameters, "/vision_node/set_parameters")
    assert client.wait_for_service(10.0)
    fut = client.call_async(
        SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in kw.items()])
    )
    assert harness.spin_until(fut.done)
    harness.node.destroy_client(client)
    return fut.result().results[0]


def test_parameters_at_run_time(harness, scene, params):
    assert _set_params(harness, **{"tracker.min_samples": 20}).successful
    assert not _set_params(harness, **{"tracker.min_samples": 1000}).successful  # > samples_per_edge
    r = _set_params(harness, **{"camera.fx": 900.0})
    assert not r.successful and "read at start only" in r.reason
    assert _set_params(harness, debug_image=False).successful
    n = len(harness.debug)
    _, _, valid = _arrays(harness.frame(scene.frame(params.start_pose, noise=True)))
    assert valid.all()
    harness.spin(0.2)
    assert len(harness.debug) == n  # no debug image any more


def test_node_refuses_invalid_parameters(tmp_path):
    argv = [find_executable("vision_node"), *ros_args({"tracker.search_range": -1.0})]
    proc = NodeProcess("vision_bad", argv, env=ros_env(), log_dir=tmp_path).start()
    deadline = time.monotonic() + 20.0
    while proc.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    code = proc.stop()
    assert code == 2 and "tracker.search_range" in proc.log_text()


def test_images_lost_before_the_vision_are_counted(harness, scene, params, tmp_path):
    """A burst faster than the node, with image_queue_depth 1: the images it never got are counted
    (publisher sequence numbers), so answered + lost = published."""
    import re
    import struct

    from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix

    ns = "/lossy"
    argv = [find_executable("vision_node"), "--ros-args", "-r", f"__ns:={ns}", "-p", "image_queue_depth:=1"]
    proc = NodeProcess("vision_lossy", argv, env=ros_env(), log_dir=tmp_path).start()
    node = harness.node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    pub_image = node.create_publisher(Image, f"{ns}/{names.IMAGE}", qos)
    pub_info = node.create_publisher(CameraInfo, f"{ns}/{names.CAMERA_INFO}", qos)
    pub_joints = node.create_publisher(JointState, f"{ns}/{names.JOINT_STATES}", qos)
    answers: list[LegEdges] = []
    node.create_subscription(LegEdges, f"{ns}/{names.LEG_EDGES}", answers.append, qos)
    try:
        assert harness.spin_until(lambda: min(p.get_subscription_count() for p in (pub_image, pub_info, pub_joints))
                                  > 0 and node.count_publishers(f"{ns}/{names.LEG_EDGES}") > 0, 20.0), proc.log_text()
        cam = params.camera
        frame = scene.frame(params.start_pose)
        t = harness.t + 10**9
        js = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in frame.q])
        js.header.stamp = harness.stamp(t)
        pub_joints.publish(js)
        info = CameraInfo(width=cam.width, height=cam.height, distortion_model="plumb_bob", d=[0.0] * 5)
        info.k = [float(v) for v in np.asarray(cam.K).ravel()]
        info.header.stamp, info.header.frame_id = harness.stamp(t), names.CAMERA_FRAME
        pub_info.publish(info)
        harness.spin(0.5)  # camera_info and the joint state taken before the burst
        data = bytearray(encode_image_prefix(names.CAMERA_FRAME, cam.height, cam.width, "mono8", cam.width)
                         + frame.res.image.tobytes())
        published = 121
        for k in range(published):  # one first (answered: the count starts), then a burst back to back
            struct.pack_into("<iI", data, STAMP_OFFSET, *divmod(t + 1000 * (k + 1), 10**9))
            pub_image.publish(bytes(data))
            if k == 0:
                assert harness.spin_until(lambda: len(answers) == 1, 10.0), proc.log_text()
        harness.spin_until(lambda: False, 2.0)
    finally:
        for e in (pub_image, pub_info, pub_joints):
            node.destroy_publisher(e)
        code = proc.stop()
    log = proc.log_text()
    assert code == 0, log
    m = re.search(r"answered (\d+) images .* (\d+) images lost before the vision", log)
    assert m, log
    answered, lost = int(m.group(1)), int(m.group(2))
    assert answered == len(answers) and lost > 0 and answered + lost == published, log
    assert "images lost before the vision" in log.split("answered")[0]  # warned while running


def test_images_older_than_max_image_age_are_skipped_and_counted(harness, scene, params):
    """Realtime: a vision that is behind skips what is too old to command with, and answers the rest."""
    f = scene.frame(params.start_pose)
    assert _set_params(harness, max_image_age=0.05).successful
    assert not _set_params(harness, max_image_age=-1.0).successful
    try:
        now = time.time_ns()
        harness.joints(f.q, now - 10**9)
        harness.spin(0.02)
        harness.image(f.res.image, now - 10**9)  # one second old when it arrives: skipped
        harness.camera_info(now - 10**9)
        harness.spin(0.3)
        assert not any(e.header.stamp == harness.stamp(now - 10**9) for e in harness.edges)
        assert "older than max_image_age" in harness.proc.log_text()
        fresh = time.time_ns()
        harness.joints(f.q, fresh)
        harness.spin(0.01)
        harness.image(f.res.image, fresh)
        harness.camera_info(fresh)
        _, _, valid = _arrays(harness.answer(fresh))  # a fresh frame is answered
        assert valid.all()
    finally:
        assert _set_params(harness, max_image_age=0.0).successful
    old = harness.t - 5 * 10**9  # 0 = answer every image, whatever its age (lockstep, replays)
    harness.t = old
    _, _, valid = _arrays(harness.frame(f))
    assert valid.all()
