"""Offline re-processing: the plumbing with stand-in stages, then the real vision and control cores
over a model-made run (images rendered by par4_sim, edges by the model, status by the controller)."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image, JointState

from par4_bag import synthetic
from par4_bag.mcap_writer import BagWriter
from par4_bag.msgdefs import definition
from par4_bag.reader import open_bag
from par4_bringup.reprocess import (
    EdgesResult,
    ReprocessError,
    ServoResult,
    line_differences,
    reprocess_servo,
    reprocess_vision,
    run,
)
from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus

T0 = 1_700_000_000_000_000_000
RATE = 50.0


class Params:  # what reprocess_vision needs of the model
    class camera:  # noqa: N801
        width, height = synthetic.WIDTH, synthetic.HEIGHT


def test_line_differences():
    # the same line with opposite orientation and another scale: no difference
    a = np.array([0.0, 1.0, -100.0])
    assert line_differences(a, -3 * a, (160, 120)) == pytest.approx((0.0, 0.0))
    # v = 100 against v = 104: 4 px; against a line rotated by 2 degrees about (160, 100): 2 deg, 0 px
    assert line_differences(a, np.array([0.0, 1.0, -104.0]), (160, 120))[1] == pytest.approx(4.0)
    r = math.radians(2)
    b = np.array([-math.sin(r), math.cos(r), 0.0])
    b[2] = -(b[0] * 160 + b[1] * 100)
    ang, off = line_differences(a, b, (160, 100))
    assert ang == pytest.approx(2.0) and off == pytest.approx(0.0, abs=1e-9)


def test_plumbing_with_stand_in_stages(tmp_path):
    bag = open_bag(synthetic.write_bag(tmp_path / "b", frames=20, rate=RATE))
    recorded = {}
    for m in bag.messages(topics=["/leg_edges"]):
        from par4_bag.decode import deserialize

        msg = deserialize(m.type_name, m.data)
        recorded[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg

    class SameVision:  # gives back what was recorded, except edge e21 now invalid
        calls = []

        def process(self, image, stamp_ns, joints):
            self.calls.append((image.shape, joints is not None))
            msg = recorded[stamp_ns]
            n_p = np.array([e.normal_pixel for e in msg.edges])
            valid = np.ones(8, dtype=bool)
            valid[2] = False
            return EdgesResult(n_p, n_p, valid)

    v = reprocess_vision(bag, SameVision(), Params)
    assert (v.frames, v.matched) == (20, 20)
    assert SameVision.calls[0] == ((synthetic.HEIGHT, synthetic.WIDTH), True)  # joints paired by stamp
    rows = {r["edge"]: r for r in v.rows}
    assert rows["e11"]["validity agrees [%]"] == 100.0 and rows["e11"]["angle max [deg]"] == pytest.approx(0.0)
    assert rows["e21"]["valid then only"] == 20 and rows["e21"]["both valid"] == 0
    assert "| e11 | 20 | 100 |" in v.markdown()

    class Recorded:  # the recorded status, with q1 off by 0.01 rad/s
        def process(self, edges, joints, stamp_ns):
            s = math.exp(-synthetic.GAIN * (stamp_ns - T0) / 1e9)  # write_bag's default t0 is T0
            qdot = np.array([0.3 * s * c for c in (1.0, -0.5, 0.8, -0.2)])
            return ServoResult(qdot + np.array([0.01, 0, 0, 0]), 0.5 * s, 1)

    s = reprocess_servo(bag, Recorded())
    assert (s.frames, s.matched) == (20, 20)
    assert s.rows[0]["abs dqdot max [rad/s]"] == pytest.approx(0.01, abs=1e-6)
    assert s.rows[1]["abs dqdot max [rad/s]"] == pytest.approx(0.0, abs=1e-6)
    assert s.overall["state agrees [%]"] == 100.0


def model_run(path, frames=12):
    """A run made with the model: rendered images, the model's edges, the controller's status."""
    render = pytest.importorskip("par4_sim.render")
    control = pytest.importorskip("par4_servo.control")
    from par4_description.geometry import igm
    from par4_description.lines import model_edges
    from par4_description.params import load_params
    from par4_servo.goal import goal_from_pose

    params = load_params()
    start, goal = params.start_pose, np.array([0.02, -0.02, -0.88, math.radians(5.0)])
    renderer = render.Renderer(params)
    ctrl = control.Controller(params, goal=goal_from_pose(params, goal))
    w = BagWriter(path, custom_data={"goal": "0.02 -0.02 -0.88 5.0"})
    topics = {"/camera/image_raw": "sensor_msgs/msg/Image", "/joint_states": "sensor_msgs/msg/JointState",
              "/leg_edges": "par4_interfaces/msg/LegEdges", "/servo/status": "par4_interfaces/msg/ServoStatus",
              "/ground_truth/pose": "geometry_msgs/msg/PoseStamped"}
    for name, t in topics.items():
        w.add_topic(name, definition(t))
    for k in range(frames):
        ns = T0 + int(k / RATE * 1e9)
        X = goal + (start - goal) * math.exp(-2.0 * k / RATE)
        q = igm(params.robot, X)
        js = JointState(name=["q1", "q2", "q3", "q4"], position=[float(v) for v in q])
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(ns, 10**9)
        w.write("/joint_states", serialize_message(js), ns + 1)
        img = renderer.render(q, X, k / RATE).image
        msg = Image(height=img.shape[0], width=img.shape[1], encoding="mono8", step=img.shape[1], data=img.tobytes())
        msg.header.stamp = js.header.stamp
        w.write("/camera/image_raw", serialize_message(msg), ns + 2)
        me = model_edges(params, q, X)
        edges = LegEdges()
        edges.header.stamp = js.header.stamp
        for i in range(8):
            edges.edges.append(LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=me.n_p.reshape(8, 3)[i].tolist(),
                                       normal_camera=me.n_c.reshape(8, 3)[i].tolist(), valid=True))
        w.write("/leg_edges", serialize_message(edges), ns + 3)
        out = ctrl.step(me.n_c, me.n_p, np.ones((4, 2), dtype=bool), q)
        st = ServoStatus(state=int(out.state), error_norm=float(out.error_norm),
                         joint_velocities=[float(v) for v in out.qdot])
        st.header.stamp = js.header.stamp
        w.write("/servo/status", serialize_message(st), ns + 4)
        pose = PoseStamped()
        pose.header.stamp = js.header.stamp
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in X[:3])
        pose.pose.orientation.z, pose.pose.orientation.w = math.sin(X[3] / 2), math.cos(X[3] / 2)
        w.write("/ground_truth/pose", serialize_message(pose), ns + 5)
    w.close()
    return open_bag(path)


def test_servo_core_reproduces_its_own_recording(tmp_path):
    bag = model_run(tmp_path / "m")
    result = run(bag, "servo")
    assert (result.frames, result.matched) == (12, 12)
    assert result.overall["state agrees [%]"] == 100.0
    assert result.overall["same command (1e-9 rad/s) [%]"] == 100.0
    assert max(r["abs dqdot max [rad/s]"] for r in result.rows) < 1e-12
    assert any("goal from bag metadata" in n for n in result.notes)
    # a changed setting shows up in the comparison
    changed = run(bag, "servo", options={"adaptive_gain": False, "gain": 2.0})
    assert max(r["abs dqdot max [rad/s]"] for r in changed.rows) > 1e-6
    assert changed.overall["same command (1e-9 rad/s) [%]"] < 100.0
    # another implementation, by module:factory
    same = run(bag, "servo", impl="par4_bringup.reprocess:ControllerStage")
    assert max(r["abs dqdot max [rad/s]"] for r in same.rows) < 1e-12
    with pytest.raises(ReprocessError, match="unknown servo parameters"):
        run(bag, "servo", options={"no_such": 1})


def test_vision_core_runs_over_the_rendered_images(tmp_path):
    bag = model_run(tmp_path / "m", frames=6)
    result = run(bag, "vision")
    assert (result.frames, result.matched) == (6, 6) and len(result.rows) == 8
    both = [r for r in result.rows if r["both valid"]]
    assert all(np.isfinite(r["angle max [deg]"]) and np.isfinite(r["offset max [px]"]) for r in both)


def test_missing_topics_and_bad_impl(tmp_path):
    w = BagWriter(tmp_path / "empty")
    w.close()
    bag = open_bag(tmp_path / "empty")
    with pytest.raises(ReprocessError, match="camera/image_raw"):
        reprocess_vision(bag, None, Params)
    with pytest.raises(ReprocessError, match="leg_edges"):
        reprocess_servo(bag, None)
    with pytest.raises(ReprocessError, match="module:factory"):
        run(bag, "vision", impl="nocolon")
    with pytest.raises(ReprocessError, match="no_such_module"):
        run(bag, "vision", impl="no_such_module:f")
