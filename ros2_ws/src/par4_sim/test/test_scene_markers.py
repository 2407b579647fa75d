"""Scene solids and markers: the nacelle plates hold the ball joints, markers point along their solids."""

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import leg_ends
from par4_sim.markers import CYLINDER, quaternion_about_z, quaternion_z_to, robot_marker_specs
from par4_sim.scene import Appearance, convex_hull, offset_convex, robot_solids

PARAMS = load_params()
X = np.array([0.05, -0.03, -0.85, np.radians(15.0)])


def rotate(qxyzw, v):
    x, y, z, w = qxyzw
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_convex_hull_and_offset():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    hull = convex_hull(square)
    assert len(hull) == 4
    big = offset_convex(hull, 0.5)
    np.testing.assert_allclose(np.sort(big[:, 0]), [-0.5, -0.5, 1.5, 1.5])


def test_plates_hold_their_ball_joints():
    q = igm(PARAMS.robot, X)
    s = robot_solids(PARAMS, q, X)
    _, B = leg_ends(PARAMS.robot, q, X)
    for plate, legs in ((s.plates[0], (2, 3)), (s.plates[1], (0, 1))):
        centre = plate.mean(axis=0)
        for i in legs:
            for j in range(2):
                p = B[i, j]
                assert abs(p[2] - plate[0, 2]) < 1e-12
                # inside the outline: on the inner side of every edge (counter-clockwise polygon)
                for k in range(len(plate)):
                    a, b = plate[k, :2], plate[(k + 1) % len(plate), :2]
                    cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
                    assert cross > 0.0, (i, j, k)
        assert np.linalg.norm(centre[:2] - X[:2]) < 0.25


def test_markers_cover_the_robot_and_cylinders_point_along_their_axis():
    q = igm(PARAMS.robot, X)
    s = robot_solids(PARAMS, q, X)
    specs = robot_marker_specs(PARAMS, s)
    by_ns = {}
    for m in specs:
        by_ns.setdefault(m.ns, []).append(m)
    assert len(by_ns["legs"]) == 8 and len(by_ns["arms"]) == 4 and len(by_ns["nacelle"]) == 3
    assert "camera" in by_ns
    assert len({(m.ns, m.id) for m in specs}) == len(specs)
    for m, (i, j) in zip(by_ns["legs"], [(i, j) for i in range(4) for j in range(2)], strict=True):
        a, b = s.legs[i, j]
        assert m.kind == CYLINDER
        np.testing.assert_allclose(m.position, 0.5 * (a + b))
        np.testing.assert_allclose(rotate(m.orientation, np.array([0.0, 0.0, 1.0])), (b - a) / np.linalg.norm(b - a),
                                   atol=1e-12)  # fmt: skip
        assert m.scale[2] == pytest.approx(PARAMS.robot.forearm_length)
        assert m.scale[0] == pytest.approx(2 * PARAMS.robot.leg_radius)


def test_quaternions():
    np.testing.assert_allclose(rotate(quaternion_z_to(np.array([0, 0, -1.0])), np.array([0, 0, 1.0])), [0, 0, -1])
    np.testing.assert_allclose(rotate(quaternion_about_z(np.pi / 2), np.array([1.0, 0, 0])), [0, 1, 0], atol=1e-12)
    assert Appearance().leg_edge > Appearance().background + 100


def test_the_marker_array_bytes_are_rclpys_serialisation_of_the_same_markers():
    """Equal once read back (colours are float32 there), and as long (rmw leaves its alignment
    padding unset: not compared)."""
    from geometry_msgs.msg import Point
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from par4_sim.markers import MARKER_TYPES, marker_array_cdr

    assert MARKER_TYPES == {"arrow": Marker.ARROW, "cube": Marker.CUBE, "cylinder": Marker.CYLINDER,
                            "triangle_list": Marker.TRIANGLE_LIST}
    specs = robot_marker_specs(PARAMS, robot_solids(PARAMS, igm(PARAMS.robot, X), X))
    stamp_ns = 1_700_000_123_456_789_012
    expected = MarkerArray()
    for spec in specs:
        m = Marker(ns=spec.ns, id=spec.id, type=MARKER_TYPES[spec.kind], action=Marker.ADD)
        m.header.frame_id = "par4_base"
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = spec.position
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = spec.orientation
        m.scale.x, m.scale.y, m.scale.z = spec.scale
        m.color.r, m.color.g, m.color.b, m.color.a = spec.color
        m.points = [Point(x=p[0], y=p[1], z=p[2]) for p in spec.points]
        expected.markers.append(m)
    assert any(spec.points for spec in specs) and len({spec.kind for spec in specs}) == 4
    data = marker_array_cdr(stamp_ns, "par4_base", specs)
    reference = serialize_message(expected)
    assert deserialize_message(data, MarkerArray) == deserialize_message(reference, MarkerArray)
    assert len(data) == len(reference)


def test_markers_of_a_robot_at_rest_are_the_same_bytes_restamped_and_a_new_pose_rebuilds_them():
    from par4_sim.markers import MarkerArrayCdr, marker_array_cdr

    q = igm(PARAMS.robot, X)
    specs = robot_marker_specs(PARAMS, robot_solids(PARAMS, q, X))
    builds = []

    def build(specs=specs):
        builds.append(1)
        return "par4_base", specs

    markers = MarkerArrayCdr()
    first = markers(1_700_000_000_100_000_000, "at rest", build)
    again = markers(1_700_000_001_250_000_007, "at rest", build)
    assert len(builds) == 1 and first == marker_array_cdr(1_700_000_000_100_000_000, "par4_base", specs)
    assert again == marker_array_cdr(1_700_000_001_250_000_007, "par4_base", specs)  # every marker's stamp
    X2 = X + np.array([0.01, 0.0, 0.0, 0.0])
    specs2 = robot_marker_specs(PARAMS, robot_solids(PARAMS, igm(PARAMS.robot, X2), X2))
    moved = markers(1_700_000_001_260_000_000, "moved", lambda: build(specs2))
    assert len(builds) == 2 and moved == marker_array_cdr(1_700_000_001_260_000_000, "par4_base", specs2)
