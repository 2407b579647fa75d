"""Teach by showing: goal edges from a recorded bag or a YAML message (no ROS graph)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from par4_bag.mcap_writer import BagWriter
from par4_bag.msgdefs import definition
from par4_description import load_params, model_edges, names
from par4_servo.goal_io import GoalFileError, load_goal_edges
from par4_servo.messages import arrays_to_edges, edges_to_arrays, pose_from_msg

PARAMS = load_params()
ALL = np.ones((4, 2), dtype=bool)


def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _write_bag(path, poses, with_joints=True):
    w = BagWriter(path, compression="none")
    w.add_topic("/" + names.LEG_EDGES, definition("par4_interfaces/msg/LegEdges"))
    if with_joints:
        w.add_topic("/" + names.JOINT_STATES, definition("sensor_msgs/msg/JointState"))
    t0 = 1_700_000_000 * 10**9
    for k, X in enumerate(poses):
        me = model_edges(PARAMS, None, X)
        t = t0 + k * 10**8
        if with_joints:
            js = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in me.q])
            js.header.stamp = _stamp(t - 10**6)
            w.write("/" + names.JOINT_STATES, serialize_message(js), t - 10**6)
            js_after = JointState(name=list(names.JOINT_NAMES), position=[0.0] * 4)
            js_after.header.stamp = _stamp(t + 10**6)  # after the edges: must not be paired
            w.write("/" + names.JOINT_STATES, serialize_message(js_after), t + 10**6)
        w.write("/" + names.LEG_EDGES, serialize_message(arrays_to_edges(me.n_c, me.n_p, ALL, _stamp(t))), t)
    w.close()
    return t0


def test_goal_from_bag_last_and_at_time(tmp_path):
    poses = [PARAMS.start_pose, PARAMS.scenarios["rotation"], PARAMS.scenarios["general"]]
    _write_bag(tmp_path / "bag", poses)
    for where, kwargs, k in ((tmp_path / "bag", {}, 2), (tmp_path / "bag", {"time": 0.15}, 1),
                             (next((tmp_path / "bag").glob("*.mcap")), {"time": 0.01}, 0)):
        msg, q, what = load_goal_edges(where, **kwargs)
        arrays, _, _ = edges_to_arrays(msg)
        me = model_edges(PARAMS, None, poses[k])
        np.testing.assert_allclose(arrays[0], me.n_c)
        np.testing.assert_allclose(q, me.q)  # the joint state closest not after the edges' stamp
        assert "bag" in what or ".mcap" in what


def test_goal_from_bag_without_joints(tmp_path):
    _write_bag(tmp_path / "bag", [PARAMS.start_pose], with_joints=False)
    msg, q, _ = load_goal_edges(tmp_path / "bag")
    assert q is None and len(msg.edges) == 8


def test_goal_from_yaml(tmp_path):
    me = model_edges(PARAMS, None, PARAMS.scenarios["general"])
    doc = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "par4_camera"}, "edges": [
        {"leg": i + 1, "edge": j + 1, "normal_pixel": me.n_p[i, j].tolist(), "normal_camera": me.n_c[i, j].tolist(),
         "residual": 0.0, "num_samples": 0, "valid": True} for i in range(4) for j in range(2)],
        "joint_positions": me.q.tolist()}
    path = tmp_path / "goal.yaml"
    path.write_text(yaml.safe_dump(doc))
    msg, q, _ = load_goal_edges(path)
    np.testing.assert_allclose(edges_to_arrays(msg)[0][1], me.n_p)
    np.testing.assert_allclose(q, me.q)


def test_bad_goal_files(tmp_path):
    with pytest.raises(GoalFileError, match="does not exist"):
        load_goal_edges(tmp_path / "nothing.mcap")
    bad = tmp_path / "bad.yaml"
    bad.write_text("edges: [{leg: 1}]\n")
    with pytest.raises(GoalFileError, match="malformed"):
        load_goal_edges(bad)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(GoalFileError):
        load_goal_edges(junk)
    _write_bag(tmp_path / "bag", [PARAMS.start_pose])
    with pytest.raises(GoalFileError, match="not in the bag"):
        load_goal_edges(tmp_path / "bag", topic="other_edges")


def test_message_conversions():
    me = model_edges(PARAMS, None, PARAMS.start_pose)
    valid = ALL.copy()
    valid[2, 1] = False
    msg = arrays_to_edges(me.n_c, me.n_p, valid)
    (n_c, n_p, v), _, _ = edges_to_arrays(msg)
    assert (v == valid).all() and not n_c[2, 1].any()
    np.testing.assert_allclose(n_c[valid], me.n_c[valid])
    msg.edges[3].leg = 3
    assert edges_to_arrays(msg)[0] is None
    del msg.edges[7]
    assert edges_to_arrays(msg)[0] is None


def test_pose_from_msg_yaw_only():
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.pose.position.x, m.pose.position.y, m.pose.position.z = 0.1, -0.1, -0.85
    m.pose.orientation.z, m.pose.orientation.w = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))
    np.testing.assert_allclose(pose_from_msg(m), [0.1, -0.1, -0.85, np.radians(20.0)])
    m.pose.orientation.x = 0.3
    with pytest.raises(ValueError, match="unit quaternion"):
        pose_from_msg(m)
    m.pose.orientation.w = float(np.sqrt(1.0 - 0.3**2 - m.pose.orientation.z**2))  # unit, but tilted
    with pytest.raises(ValueError, match="about z"):
        pose_from_msg(m)
