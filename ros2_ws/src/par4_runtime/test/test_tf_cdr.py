"""tf_message_cdr: the bytes rclpy's serialisation writes for the same TFMessage."""

import math

import numpy as np

from par4_description import load_params
from par4_description.geometry import igm
from par4_description.tf import robot_transforms
from par4_runtime.cdr import tf_message_cdr


def test_tf_message_cdr_is_rclpy_serialisation():
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    params = load_params()
    X = np.array([0.05, -0.03, -0.85, math.radians(12.0)])
    ts = robot_transforms(params.robot, igm(params.robot, X), X)
    stamp = 1_700_000_123_456_789_012
    msg = TFMessage()
    for t in ts:
        m = TransformStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.header.frame_id, m.child_frame_id = t.parent, t.child
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t.translation
        r = m.transform.rotation
        r.x, r.y, r.z, r.w = t.rotation
        msg.transforms.append(m)
    ours = tf_message_cdr(stamp, ts)
    # rmw leaves its alignment padding unset: compare the messages and the length, not the padding
    assert deserialize_message(ours, TFMessage) == msg and len(ours) == len(serialize_message(msg))
