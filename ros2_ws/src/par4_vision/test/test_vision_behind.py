"""A vision that falls behind the camera (realtime, ``queue_policy newest``): stopped with SIGSTOP
while frames keep coming, it answers the newest frame when it runs again and counts the others as
skipped; a vision answering every image (lockstep) answers each of them, in order."""

from __future__ import annotations

import array
import re
import signal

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
from par4_runtime.stamps import stamp_ns

pytestmark = pytest.mark.ros

PERIOD_NS = 4_000_000  # a 250 Hz camera's stamps
STALLED = 8  # frames published while the vision is stopped


class Camera:
    """Publishes frames as the simulator does (joint state, image, camera_info: one stamp)."""

    def __init__(self, params, frame) -> None:
        self.node = Node("camera_tester")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = self.node.create_publisher(Image, names.IMAGE, qos)
        self.pub_info = self.node.create_publisher(CameraInfo, names.CAMERA_INFO, qos)
        self.pub_joints = self.node.create_publisher(JointState, names.JOINT_STATES, qos)
        self.edges: list[int] = []  # stamps answered, in arrival order
        self.node.create_subscription(LegEdges, names.LEG_EDGES, lambda m: self.edges.append(stamp_ns(m.header.stamp)),
                                      qos)
        cam = params.camera
        self.info = CameraInfo(width=cam.width, height=cam.height, distortion_model="plumb_bob", d=[0.0] * 5,
                               k=[float(v) for v in np.asarray(cam.K).ravel()])
        self.image = Image(height=cam.height, width=cam.width, encoding="mono8", step=cam.width,
                           data=array.array("B", frame.res.image.astype(np.uint8).tobytes()))
        self.joints = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in frame.q])
        self.t = 1_700_000_000 * 1_000_000_000

    def spin_until(self, pred, timeout: float = 60.0) -> bool:
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            rclpy.spin_once(self.node, timeout_sec=0.01)
        return bool(pred())

    def publish(self) -> int:
        self.t += PERIOD_NS
        stamp = Time(sec=self.t // 10**9, nanosec=self.t % 10**9)
        for msg in (self.joints, self.image, self.info):
            msg.header.stamp = stamp
            msg.header.frame_id = names.CAMERA_FRAME
        self.pub_joints.publish(self.joints)
        self.pub_image.publish(self.image)
        self.pub_info.publish(self.info)
        return self.t


def _stall_and_resume(params, frame, tmp_path, policy: str) -> tuple[list[int], list[int], str]:
    """Three frames answered, the vision stopped for STALLED frames, then resumed: -> (stamps
    published during the stall, stamps answered after it, the vision's log)."""
    rclpy.init()
    argv = [find_executable("vision_node"), *ros_args({"queue_policy": policy, "max_image_age": 0.0})]
    proc = NodeProcess("vision", argv, env=ros_env(), log_dir=tmp_path).start()
    cam = Camera(params, frame)
    try:
        assert cam.spin_until(lambda: cam.pub_image.get_subscription_count() > 0
                              and cam.pub_joints.get_subscription_count() > 0
                              and cam.node.count_publishers(names.LEG_EDGES) > 0, 90.0), proc.log_text()
        for _ in range(3):  # running: each frame answered
            t = cam.publish()
            assert cam.spin_until(lambda t=t: t in cam.edges), proc.log_text()
        before = len(cam.edges)
        proc.send(signal.SIGSTOP)
        try:
            stalled = [cam.publish() for _ in range(STALLED)]
            cam.spin_until(lambda: False, 0.2)  # the samples reach the stopped reader's side
        finally:
            proc.send(signal.SIGCONT)
        assert cam.spin_until(lambda: stalled[-1] in cam.edges), proc.log_text()
        cam.spin_until(lambda: False, 0.3)  # anything answered later would show here
        after = cam.edges[before:]
    finally:
        cam.node.destroy_node()
        rclpy.try_shutdown()
        code = proc.stop()
    log = proc.log_text()
    assert code == 0, log
    return stalled, after, log


def test_a_vision_behind_answers_the_newest_frame_and_counts_the_skipped(params, scene, tmp_path):
    stalled, after, log = _stall_and_resume(params, scene.frame(params.start_pose), tmp_path, "newest")
    assert after[-1] == stalled[-1] and after == sorted(after), (after, stalled)
    m = re.search(r"answered (\d+) images .* (\d+) images lost before the vision .* (\d+) skipped as older than "
                  r"max_image_age, (\d+) skipped for a newer image", log)
    assert m, log
    answered, lost, too_old, newer = map(int, m.groups())
    assert lost == 0 and too_old == 0
    # every frame of the stall is answered or counted as skipped; the backlog is not answered
    assert len(after) + newer == STALLED and newer >= 1 and len(after) < STALLED, (after, newer)
    assert answered == 3 + len(after)
    assert "for a newer one" in log.split("answered")[0]  # warned while running


def test_a_vision_answering_every_image_answers_the_whole_backlog_in_order(params, scene, tmp_path):
    stalled, after, log = _stall_and_resume(params, scene.frame(params.start_pose), tmp_path, "every")
    assert after == stalled, (after, stalled)
    assert re.search(r", 0 skipped for a newer image", log), log
