"""The one JointState parser, the stamp helpers and the "closest not after" buffer."""

from __future__ import annotations

import contextlib
import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from par4_description import names
from par4_runtime.joint_states import NON_FINITE, joints_from_msg
from par4_runtime.stamps import StampedBuffer, set_stamp, stamp_ns


def test_named_joints_in_any_order_are_reordered():
    js = JointState(name=["q3", "q1", "q2", "q4", "extra"], position=[3.0, 1.0, 2.0, 4.0, 9.0])
    q, why = joints_from_msg(js)
    assert why == "" and q.tolist() == [1.0, 2.0, 3.0, 4.0]


def test_unnamed_joints_are_four_positions_in_joint_names_order():
    q, why = joints_from_msg(JointState(position=[1.0, 2.0, 3.0, 4.0]))
    assert why == "" and q.tolist() == [1.0, 2.0, 3.0, 4.0]
    q, why = joints_from_msg(JointState(position=[1.0, 2.0, 3.0]))
    assert q is None and "3 positions" in why


def test_wrong_sizes_and_missing_joints_are_refused():
    q, why = joints_from_msg(JointState(name=list(names.JOINT_NAMES), position=[0.0] * 3))
    assert q is None and "4 names but 3 positions" in why
    q, why = joints_from_msg(JointState(name=["q1", "q2", "q3"], position=[0.0] * 3))
    assert q is None and "missing joints ['q4']" in why


def test_nan_and_inf_are_refused_naming_the_joint():
    for bad in (math.nan, math.inf, -math.inf):
        q, why = joints_from_msg(JointState(name=list(names.JOINT_NAMES), position=[0.0, 0.0, bad, 0.0]))
        assert q is None and why.startswith(NON_FINITE) and "q3" in why
        q, why = joints_from_msg(JointState(position=[bad, 0.0, 0.0, 0.0]))
        assert q is None and why.startswith(NON_FINITE) and "q1" in why


def test_stamp_round_trip():
    t = set_stamp(Time(), 1_797_000_000_999_999_999)
    assert (t.sec, t.nanosec) == (1_797_000_000, 999_999_999)
    assert stamp_ns(t) == 1_797_000_000_999_999_999 and stamp_ns(Time(sec=2, nanosec=5)) == 2_000_000_005


def test_stamped_buffer_gives_the_closest_not_after():
    b = StampedBuffer(capacity=3)
    assert b.at_or_before(10) is None
    for t in (30, 10, 20):  # out of order
        b.add(t, f"v{t}")
    assert b.at_or_before(25) == (20, "v20") and b.at_or_before(30) == (30, "v30")
    assert b.at_or_before(9) is None and b.newest_stamp() == 30
    b.add(20, "new")  # same stamp: replaced
    assert b.at_or_before(20) == (20, "new") and len(b) == 3
    b.add(40, "v40")  # capacity: the smallest stamp goes
    assert b.at_or_before(15) is None and len(b) == 3


def test_unbounded_buffer_keeps_everything():
    b = StampedBuffer(capacity=None)
    for t in range(1000, 0, -1):
        b.add(t, t)
    assert len(b) == 1000 and b.at_or_before(1) == (1, 1) and b.at_or_before(10**9) == (1000, 1000)


def test_joint_states_read_from_cdr_follow_the_same_rule():
    """JointStateCdr (raw bytes, names compared with the last accepted) answers as joints_from_msg,
    also when the names change, are reordered, or a message after an accepted one is bad."""
    import numpy as np
    from rclpy.serialization import serialize_message

    from par4_runtime.joint_states import JointStateCdr

    cases = [
        JointState(name=list(names.JOINT_NAMES), position=[1.0, 2.0, 3.0, 4.0], velocity=[0.5] * 4),
        JointState(name=list(names.JOINT_NAMES), position=[1.5, 2.0, 3.0, 4.0]),  # same names: cached order
        JointState(name=list(names.JOINT_NAMES), position=[0.0, math.nan, 0.0, 0.0]),  # NaN after an accepted one
        JointState(name=list(names.JOINT_NAMES), position=[0.0] * 3),  # same names, too few positions
        JointState(name=["q3", "q1", "q2", "q4", "extra"], position=[3.0, 1.0, 2.0, 4.0, 9.0]),
        JointState(name=["q3", "q1", "q2", "q4", "extra"], position=[3.0, 1.0, 2.0, math.inf, 9.0]),
        JointState(name=["q1", "q2", "q1", "q4", "q3"], position=[1.0, 2.0, 3.0, 4.0, 5.0]),  # a repeated name
        JointState(position=[1.0, 2.0, 3.0, 4.0]),
        JointState(position=[1.0, 2.0, 3.0]),
        JointState(name=["q1", "q2", "q3"], position=[0.0] * 3),
        JointState(name=list(names.JOINT_NAMES), position=[4.0, 3.0, 2.0, 1.0]),
    ]
    reader = JointStateCdr()
    for k, msg in enumerate(cases * 2):
        msg.header.stamp = set_stamp(Time(), 1_797_000_000_000_000_000 + k)
        msg.header.frame_id = "f" * (k % 5)  # the names start at every alignment
        t, q, why = reader.read(serialize_message(msg))
        q_ref, why_ref = joints_from_msg(msg)
        assert t == stamp_ns(msg.header.stamp) and why == why_ref, (k, why, why_ref)
        assert (q is None and q_ref is None) or np.array_equal(q, q_ref), (k, q, q_ref)


def test_joint_state_bytes_that_are_no_joint_state_raise_the_reader_error():
    from rclpy.serialization import serialize_message

    from par4_runtime.joint_states import JointStateCdr, JointStateCdrError

    data = serialize_message(JointState(name=list(names.JOINT_NAMES), position=[1.0, 2.0, 3.0, 4.0]))
    reader = JointStateCdr()
    for _ in range(2):  # the second time with the names cached
        for n in range(len(data)):
            with contextlib.suppress(JointStateCdrError):  # every other exception type fails the test
                reader.read(data[:n])
        reader.read(data)


def test_read_joint_state_reads_what_the_reader_reads_and_names_bytes_nobody_reads():
    import pytest
    from rclpy.serialization import serialize_message

    from par4_runtime.joint_states import JointStateCdr, JointStateCdrError, read_joint_state

    msg = JointState(name=list(names.JOINT_NAMES), position=[1.0, 2.0, 3.0, 4.0])
    msg.header.stamp = set_stamp(Time(), 1_797_000_000_123_456_789)
    t, q, why = read_joint_state(JointStateCdr(), serialize_message(msg))
    assert t == 1_797_000_000_123_456_789 and list(q) == [1.0, 2.0, 3.0, 4.0] and why == ""
    with pytest.raises(JointStateCdrError, match="encapsulation"):
        read_joint_state(JointStateCdr(), b"\x07" * 40)
