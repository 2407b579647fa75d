"""The stamped joint-velocity command (par4_runtime.joint_command): rclpy's bytes, and the reading rule."""

import math

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from par4_description import names
from par4_runtime.joint_command import JointCommandCdr, velocities_from_msg

STAMPS = (0, 1_700_000_123_456_789_012, 5 * 1_000_000_000 + 999_999_999)


def test_encoded_command_is_the_message_rclpy_reads():
    cdr = JointCommandCdr()
    rng = np.random.default_rng(3)
    for stamp in STAMPS:
        qdot = rng.normal(size=4)
        want = JointState(name=list(names.JOINT_NAMES), velocity=qdot.tolist())
        want.header.frame_id = names.BASE_FRAME
        want.header.stamp.sec, want.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        got = cdr.encode(stamp, qdot)
        # rclpy's bytes differ only in what they leave in the alignment padding (not zeroed)
        assert deserialize_message(got, JointState) == want
        assert deserialize_message(bytes(serialize_message(want)), JointState) == want


def test_velocities_read_by_name_in_any_order_or_unnamed():
    msg = JointState(name=["q3", "extra", "q1", "q4", "q2"], velocity=[3.0, 9.0, 1.0, 4.0, 2.0])
    v, why = velocities_from_msg(msg)
    assert why == "" and v.tolist() == [1.0, 2.0, 3.0, 4.0]
    v, why = velocities_from_msg(JointState(velocity=[0.1, 0.2, 0.3, 0.4]))
    assert why == "" and v.tolist() == [0.1, 0.2, 0.3, 0.4]


def test_malformed_commands_are_refused_with_a_reason():
    cases = [
        (JointState(name=["q1", "q2", "q3", "q4"], velocity=[0.1, 0.2, 0.3]), "names but"),
        (JointState(name=["q1", "q2", "q3", "q5"], velocity=[0.1, 0.2, 0.3, 0.4]), "missing joints ['q4']"),
        (JointState(velocity=[0.1, 0.2, 0.3]), "no names and 3"),
        (JointState(name=list(names.JOINT_NAMES), velocity=[0.1, math.nan, 0.3, 0.4]), "NaN or infinite velocity"),
        (JointState(name=list(names.JOINT_NAMES), velocity=[0.1, 0.2, math.inf, 0.4]), "['q3']"),
        (JointState(name=list(names.JOINT_NAMES), position=[0.0] * 4), "names but 0 velocities"),
    ]
    for msg, text in cases:
        v, why = velocities_from_msg(msg)
        assert v is None and text in why, (msg, why)
