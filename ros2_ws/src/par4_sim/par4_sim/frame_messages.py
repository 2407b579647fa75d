"""The simulator's per-frame messages as CDR bytes: serialised once, patched per publish.

camera_info, the joint state, the ground-truth pose and /tf go out at 250-500 Hz; each is the message
rclpy would write (``serialize_message`` of it, once), with only its stamp and numbers packed in
(:class:`par4_runtime.cdr.StampedCdr`, :class:`par4_runtime.cdr.TfCdrTemplate`), instead of rclpy's
conversion of a Python message at every publish. ``Publisher.publish(bytes)`` sends them as they are.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, JointState

from par4_description import names
from par4_description.params import RobotParams
from par4_description.tf import robot_transforms
from par4_runtime.cdr import StampedCdr, TfCdrTemplate, float64_block

__all__ = ["FrameMessages"]

_POSE_SENTINEL = (1.25, 2.25, 3.25, 4.25, 5.25, 6.25, 7.25)


class FrameMessages:
    """Bytes of the sim's messages: ``camera_info`` (the given message, restamped), ``joint_state``
    (the encoders and velocities, frame ``BASE_FRAME``), ``pose`` (the ground truth X), ``tf`` (the
    robot's transforms at q, X, :func:`par4_description.tf.robot_transforms`)."""

    def __init__(self, camera_info: CameraInfo, robot: RobotParams, q: np.ndarray, X: np.ndarray) -> None:
        self.robot = robot
        self._info = StampedCdr(serialize_message(camera_info))
        js = JointState(name=list(names.JOINT_NAMES), position=[1.25, 2.25, 3.25, 4.25],
                        velocity=[5.25, 6.25, 7.25, 8.25])
        js.header.frame_id = names.BASE_FRAME
        raw = serialize_message(js)
        self._js = StampedCdr(raw, [(float64_block(raw, js.position), 4), (float64_block(raw, js.velocity), 4)])
        pose = PoseStamped()
        pose.header.frame_id = names.BASE_FRAME
        p, o = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = _POSE_SENTINEL
        raw = serialize_message(pose)
        self._pose = StampedCdr(raw, [(float64_block(raw, _POSE_SENTINEL), 7)])
        self._tf = TfCdrTemplate([(t.parent, t.child) for t in robot_transforms(robot, q, X)])

    def camera_info(self, stamp_ns: int) -> bytes:
        return self._info.encode(stamp_ns)

    def joint_state(self, stamp_ns: int, position: np.ndarray, velocity: np.ndarray) -> bytes:
        return self._js.encode(stamp_ns, np.asarray(position, dtype=float).tolist(),
                               np.asarray(velocity, dtype=float).tolist())

    def pose(self, stamp_ns: int, X: np.ndarray) -> bytes:
        x, y, z, theta = (float(v) for v in X)
        return self._pose.encode(stamp_ns, (x, y, z, 0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)))

    def tf(self, stamp_ns: int, q: np.ndarray, X: np.ndarray) -> bytes:
        return self._tf.encode(stamp_ns, robot_transforms(self.robot, q, X))
