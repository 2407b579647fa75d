"""The sim's message templates (par4_runtime.cdr.StampedCdr, TfCdrTemplate): the messages rclpy writes."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, JointState
from tf2_msgs.msg import TFMessage

from par4_description import load_params
from par4_description.geometry import igm
from par4_description.tf import Transform, robot_transforms
from par4_runtime.cdr import StampedCdr, TfCdrTemplate, float64_block, tf_message_cdr

STAMPS = (0, 1_700_000_123_456_789_012, 5 * 1_000_000_000 + 999_999_999)


def test_joint_state_template_gives_the_message():
    js = JointState(name=["q1", "q2", "q3", "q4"], position=[1.25, 2.25, 3.25, 4.25], velocity=[5.25, 6.25, 7.25, 8.25])
    js.header.frame_id = "par4_base"
    raw = serialize_message(js)
    t = StampedCdr(raw, [(float64_block(raw, js.position), 4), (float64_block(raw, js.velocity), 4)])
    rng = np.random.default_rng(2)
    for stamp in STAMPS:
        q, v = rng.normal(size=4).tolist(), rng.normal(size=4).tolist()
        got = deserialize_message(t.encode(stamp, q, v), JointState)
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        js.position, js.velocity = q, v
        assert got == js


def test_pose_and_camera_info_templates_give_the_messages():
    pose = PoseStamped()
    pose.header.frame_id = "par4_base"
    p, o = pose.pose.position, pose.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = 1.25, 2.25, 3.25, 4.25, 5.25, 6.25, 7.25
    raw = serialize_message(pose)
    t = StampedCdr(raw, [(float64_block(raw, (1.25, 2.25, 3.25, 4.25, 5.25, 6.25, 7.25)), 7)])
    info = CameraInfo(width=640, height=480, distortion_model="plumb_bob", d=[0.1, 0.0, 0.0, 0.0, 0.0],
                      k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
    info.header.frame_id = "camera_optical"
    ti = StampedCdr(serialize_message(info))
    for stamp in STAMPS:
        th = 0.3
        got = deserialize_message(t.encode(stamp, (0.1, -0.2, -0.85, 0.0, 0.0, math.sin(th), math.cos(th))),
                                  PoseStamped)
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = 0.1, -0.2, -0.85, 0.0, 0.0, math.sin(th), math.cos(th)
        assert got == pose
        info.header.stamp.sec, info.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        assert deserialize_message(ti.encode(stamp), CameraInfo) == info


def test_a_block_must_be_found_once():
    raw = serialize_message(JointState(position=[1.0, 1.0], velocity=[1.0, 1.0]))
    with pytest.raises(ValueError):
        float64_block(raw, [1.0])  # four times
    with pytest.raises(ValueError):
        float64_block(raw, [9.5])  # absent


def test_tf_template_writes_tf_message_cdr_bytes():
    params = load_params()
    rng = np.random.default_rng(3)
    X = np.array([0.05, -0.03, -0.85, math.radians(12.0)])
    t = TfCdrTemplate([(tr.parent, tr.child) for tr in robot_transforms(params.robot, igm(params.robot, X), X)])
    for stamp in STAMPS:
        X = X + rng.normal(0.0, 1e-3, 4)
        ts = robot_transforms(params.robot, igm(params.robot, X), X)
        assert t.encode(stamp, ts) == tf_message_cdr(stamp, ts)
        assert len(deserialize_message(t.encode(stamp, ts), TFMessage).transforms) == len(ts)
    other = [Transform("a", "b", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))]
    assert t.encode(7, other) == tf_message_cdr(7, other)  # other frames: written the general way
