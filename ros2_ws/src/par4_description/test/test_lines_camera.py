"""Camera conversions and cylinder edges (seed eqs. 1-5, model.md "Edges of a leg")."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from par4_description import geometry as g
from par4_description import lines
from par4_description.camera import CameraModel


@pytest.fixture(params=["default", "tilted", "perleg0", "perleg1", "perleg2"])
def any_params(request, params, tilted_params, perleg_worlds):
    """The default file, a tilted camera, and three drawn per-leg geometries (conftest.perleg_worlds)."""
    if request.param.startswith("perleg"):
        return perleg_worlds[int(request.param[-1])]
    return params if request.param == "default" else tilted_params


def test_frame_round_trips(any_params):
    cam = CameraModel(any_params.camera)
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(5, 7, 3))
    assert np.allclose(cam.to_base(cam.to_camera(pts)), pts)
    assert np.allclose(cam.vector_to_base(cam.vector_to_camera(pts)), pts)
    # the camera centre maps to the origin of F_c
    assert np.allclose(cam.to_camera(cam.btc), 0.0)
    assert np.allclose(cam.bRc @ cam.cRb, np.eye(3))


def test_pixel_round_trips(any_params):
    cam = CameraModel(any_params.camera)
    rng = np.random.default_rng(2)
    uv = rng.uniform([0, 0], [640, 480], size=(10, 2))
    xn = cam.pixel_to_normalized(uv)
    assert xn.shape == (10, 3) and np.allclose(xn[:, 2], 1.0)
    assert np.allclose(cam.normalized_to_pixel(xn), uv)
    assert np.allclose(cam.normalized_to_pixel(xn[:, :2]), uv)
    assert np.allclose(cam.project(3.7 * xn), uv)  # any depth along the ray
    assert np.all(np.isnan(cam.project(np.array([0.1, 0.2, -1.0]))))
    # lines: pixel <-> camera
    n = rng.normal(size=(4, 2, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    p = cam.pixel_line_from_camera(n)
    assert np.allclose(np.linalg.norm(p, axis=-1), 1.0)
    assert np.allclose(cam.camera_line_from_pixel(p), n)
    # a point on the camera-frame line is on the pixel line
    xy = np.cross(n[0, 0], [0.0, 0.0, 1.0])  # any vector orthogonal to n: a point direction on the plane
    x_h = np.cross(n[0, 0], xy)  # lies in the plane n . x = 0
    assert abs(p[0, 0] @ np.append(cam.normalized_to_pixel(x_h), 1.0)) < 1e-12 * np.linalg.norm(x_h)


def test_edge_properties(any_params, poses):
    R = any_params.robot.leg_radius
    cam = CameraModel(any_params.camera)
    for X in poses:
        me = lines.model_edges(any_params, None, X, camera=cam)
        n, A, u = me.n_c, me.A_c, me.u_c
        assert n.shape == me.n_p.shape == (4, 2, 3) and me.end_pixels.shape == (4, 2, 2)
        assert np.allclose(np.einsum("ijk,ik->ij", n, u), 0.0, atol=1e-14)  # n . u = 0
        assert np.allclose(np.linalg.norm(n, axis=-1), 1.0)  # |n| = 1
        for t in (0.0, 0.3, 0.8, -2.0):  # A . n = -R for every point of the axis
            assert np.allclose(np.einsum("ijk,ik->ij", n, A + t * u), -R, atol=1e-14)
        # label rule: edge 1 has n . n_hat > 0, n_hat parallel to a x b
        n_vec = np.cross(A, u)
        n_hat = n_vec / np.linalg.norm(n_vec, axis=1, keepdims=True)
        a, b = A / A[:, 2:], me.B_c / me.B_c[:, 2:]
        axb = np.cross(a, b)
        assert np.allclose(axb / np.linalg.norm(axb, axis=1, keepdims=True), n_hat)
        s = np.einsum("ijk,ik->ij", n, n_hat)
        assert np.all(s[:, 0] > 0) and np.all(s[:, 1] < 0)
        # the leg direction from its two edges
        assert np.allclose(lines.leg_direction_from_edges(n), u)
        # the interior (the axis) is on the negative side of both pixel lines
        pa = np.concatenate([me.end_pixels[:, 0], np.ones((4, 1))], axis=1)
        assert np.all(np.einsum("ijk,ik->ij", me.n_p, pa) < 0)
        assert np.all(me.visible)
        assert np.allclose(lines.leg_axes(any_params, me.q, X)[0], A)


def test_silhouette_points_lie_on_the_pixel_lines(any_params, poses):
    """The edge j is the image of the generator A + R n^j + t u (where the tangent plane with
    normal n^j passes through the camera centre): its pixels satisfy p_n . (u, v, 1) = 0."""
    R = any_params.robot.leg_radius
    cam = CameraModel(any_params.camera)
    t = np.linspace(0.0, 0.8, 9)
    for X in poses[:10]:
        me = lines.model_edges(any_params, None, X, camera=cam)
        for i, j in itertools.product(range(4), range(2)):
            pts = me.A_c[i] + R * me.n_c[i, j] + t[:, None] * me.u_c[i]
            # the points are on the cylinder surface ...
            d = pts - me.A_c[i]
            radial = d - np.outer(d @ me.u_c[i], me.u_c[i])
            assert np.allclose(np.linalg.norm(radial, axis=1), R)
            # ... and their pixels are on the edge line
            uv1 = np.concatenate([cam.project(pts), np.ones((len(t), 1))], axis=1)
            assert np.all(np.abs(uv1 @ me.n_p[i, j]) / np.linalg.norm(uv1, axis=1) < 1e-12)
            # the opposite point A - R n^j is inside the silhouette (negative side of both lines)
            inner = cam.project(me.A_c[i] - 0.5 * R * me.n_c[i, j])
            assert np.append(inner, 1.0) @ me.n_p[i, j] < 0


def test_visibility_and_distance_margins(params):
    """Over the workspace every leg end projects inside the image (measured: >= 25 px from the
    border; model.md says 35 px) and, on these samples, each leg axis passes >= 3 R from the camera
    centre (model.md says 10 R; see the next test for poses of the box where it is < R)."""
    rng = np.random.default_rng(11)
    ws = params.workspace
    corners = np.array(list(itertools.product(*zip(ws.lower, ws.upper, strict=True))))
    margins, dist = [], []
    for X in np.vstack([corners, g.random_poses(params, 300, rng)]):
        me = lines.model_edges(params, None, X)
        px = me.end_pixels
        margins.append(min(px[..., 0].min(), 640 - px[..., 0].max(), px[..., 1].min(), 480 - px[..., 1].max()))
        dist.append(np.linalg.norm(np.cross(me.A_c, me.u_c), axis=1).min() / params.robot.leg_radius)
        assert np.all(me.visible)
    assert min(margins) > 20.0
    assert min(dist) > 3.0


def test_pure_rotation_leaves_legs_3_and_4_unchanged(params):
    X0 = params.start_pose
    X1 = params.scenarios["rotation"]
    assert np.allclose(X0[:3], X1[:3]) and X0[3] != X1[3]
    e0, e1 = lines.model_edges(params, None, X0), lines.model_edges(params, None, X1)
    assert np.allclose(e0.n_c[2:], e1.n_c[2:], atol=1e-14) and np.allclose(e0.n_p[2:], e1.n_p[2:], atol=1e-14)
    assert not np.allclose(e0.n_c[:2], e1.n_c[:2], atol=1e-3)
    assert np.allclose(g.igm(params.robot, X0)[2:], g.igm(params.robot, X1)[2:])


def test_edge_normals_refuse_an_axis_through_the_camera():
    A = np.array([[0.0, 0.005, 0.0], [0.3, 0.0, 1.0], [0.0, 0.3, 1.0], [-0.3, 0.0, 1.0]])
    u = np.tile([1.0, 0.0, 0.0], (4, 1))
    with pytest.raises(ValueError, match="leg 1: axis passes within R"):
        lines.edge_normals(A, u, 0.01)
    with pytest.raises(ValueError, match="shape"):
        lines.edge_normals(A[:3], u[:3], 0.01)


def test_orient_line(params):
    me = lines.model_edges(params, None, params.start_pose)
    flipped = me.n_p.copy()
    flipped[1, 0] *= -1.0
    flipped[3, 1] *= -1.0
    interior = np.repeat(me.end_pixels[:, None, 0], 2, axis=1)  # A_i1 pixel, for both edges: (4, 2, 2)
    assert np.allclose(lines.orient_line(flipped, interior), me.n_p)
    assert np.allclose(lines.orient_line(me.n_p, interior), me.n_p)
    # camera-space line with a homogeneous interior point
    a = me.A_c[2] / me.A_c[2, 2]
    assert np.allclose(lines.orient_line(-me.n_c[2, 0], a), me.n_c[2, 0])


def test_model_edges_flags_legs_out_of_view(params):
    p = params
    from par4_description.params import load_params

    narrow = load_params(overrides={"camera.width": 300, "camera.cx": 150.0})
    me = lines.model_edges(narrow, None, p.start_pose)
    assert not np.all(me.visible) and np.any(me.visible)


def test_degenerate_poses_exist_inside_the_workspace(params):
    """Found by sampling (1 pose in 40 000 of the box has a leg axis within R of the camera centre,
    0.4 % within 10 R): the edges of leg 1 do not exist there and model_edges says so."""
    X = np.array([0.14309911, 0.11982012, -0.90814016, -0.42895925])
    assert g.in_workspace(params, X)
    d = g.leg_axis_distances(params, X)
    assert d[0] < params.robot.leg_radius and np.all(d[1:] > 50 * params.robot.leg_radius)
    with pytest.raises(ValueError, match="leg 1: axis passes within R"):
        lines.model_edges(params, None, X)
    me = lines.model_edges(params, None, params.start_pose)
    assert np.allclose(
        g.leg_axis_distances(params, params.start_pose), np.linalg.norm(np.cross(me.A_c, me.u_c), axis=1)
    )


def test_random_poses_can_avoid_degenerate_poses(params):
    rng = np.random.default_rng(4)
    P = g.random_poses(params, 100, rng, min_axis_distance=10 * params.robot.leg_radius)
    assert P.shape == (100, 4) and all(g.in_workspace(params, X) for X in P)
    assert min(g.leg_axis_distances(params, X).min() for X in P) >= 10 * params.robot.leg_radius
