"""The renderer's compiled geometry (par4_sim.sim_kernels.cylinder_outlines, solid_axes) against the
numpy forms they replace (the cylinders' kept here as the oracle, scene.robot_solids), and the images
drawn with either: equal pixel for pixel."""

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import random_poses
from par4_sim.render import Renderer, RenderOptions, cylinder_edge_normals
from par4_sim.scene import robot_solids
from par4_sim.sim_kernels import cylinder_outlines

PARAMS = load_params()


def _line_through(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    ln = np.empty((len(p), 3))
    np.subtract(p[:, 1], q[:, 1], out=ln[:, 0])
    np.subtract(q[:, 0], p[:, 0], out=ln[:, 1])
    np.subtract(p[:, 0] * q[:, 1], p[:, 1] * q[:, 0], out=ln[:, 2])
    return ln / np.maximum(np.hypot(ln[:, 0], ln[:, 1]), 1e-300)[:, None]


def _orient(lines: np.ndarray, inside: np.ndarray) -> np.ndarray:
    side = lines[:, 0] * inside[:, 0] + lines[:, 1] * inside[:, 1] + lines[:, 2]
    return np.where((side > 0.0)[:, None], -lines, lines)


def numpy_cylinders(r: Renderer, ends_b: np.ndarray, radius: np.ndarray):
    """The oracle: Renderer._cylinders in numpy."""
    e_c = ends_b @ r._cRb.T + r._ctb
    A, B = e_c[:, 0], e_c[:, 1]
    d = B - A
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    n_c, valid = cylinder_edge_normals(A, u, radius)
    rr = radius[:, None]
    rn0, rn1 = rr * n_c[:, 0], rr * n_c[:, 1]
    pts = np.stack((A + rn0, B + rn0, B + rn1, A + rn1), axis=1)
    valid &= np.all(pts[..., 2] > 1e-6, axis=1)
    z = pts[..., 2:3]
    with np.errstate(invalid="ignore", divide="ignore"):
        corners = (pts @ r._K.T)[..., :2] / np.where(z > 1e-9, z, np.nan)
    p_n = n_c @ r._K_inv
    edges = p_n / np.maximum(np.hypot(p_n[..., 0], p_n[..., 1]), 1e-300)[..., None]
    end_a = _orient(_line_through(corners[:, 0], corners[:, 3]), corners[:, 1])
    end_b = _orient(_line_through(corners[:, 1], corners[:, 2]), corners[:, 0])
    lines = np.concatenate((edges, end_a[:, None], end_b[:, None]), axis=1)
    valid &= np.all(np.isfinite(lines), axis=(1, 2)) & np.all(np.isfinite(corners), axis=(1, 2))
    return lines, corners, n_c, valid, 0.5 * (A[:, 2] + B[:, 2])


def test_the_kernel_equals_the_numpy_form():
    r = Renderer(PARAMS)
    rng = np.random.default_rng(8)
    radius = r._cyl_radius
    cases = []
    for X in random_poses(PARAMS, 30, rng):  # the robot's cylinders, as Renderer._primitives takes them
        s = robot_solids(PARAMS, igm(PARAMS.robot, X), X, r.appearance, r._outlines)
        cases.append(np.concatenate((s.legs[:, 0], s.legs[:, 1], s.arms, s.crossbars, s.rod[None])))
    for _ in range(30):  # anywhere, some behind the camera or through its centre
        ends = rng.normal(0.0, 0.6, (len(radius), 2, 3)) + np.array([0.0, 0.0, -0.8])
        ends[0] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]]
        cases.append(ends)
    for ends in cases:
        got = cylinder_outlines(ends, radius, r._cRb, r._ctb, r._K, r._K_inv)
        want = numpy_cylinders(r, ends, radius)
        assert np.array_equal(got[3], want[3])
        ok = want[3]
        for g, w in zip(got[:3], want[:3], strict=True):
            np.testing.assert_allclose(g[ok], w[ok], rtol=1e-12, atol=1e-9)  # px: to rounding
        np.testing.assert_allclose(got[4], want[4], rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("options", [RenderOptions(), RenderOptions(noise_sigma=3.0, blur_sigma=1.0)])
def test_images_are_those_of_the_numpy_form(options, monkeypatch):
    rng = np.random.default_rng(9)
    poses = random_poses(PARAMS, 30, rng)
    fast = Renderer(PARAMS, RenderOptions(**vars(options)))
    slow = Renderer(PARAMS, RenderOptions(**vars(options)))
    monkeypatch.setattr(slow, "_cylinders", lambda ends, radius: numpy_cylinders(slow, ends, radius))
    monkeypatch.setattr(slow, "_solids", lambda q, X: robot_solids(PARAMS, q, X, slow.appearance, slow._outlines))
    for X in poses:
        q = igm(PARAMS.robot, X)
        a, b = fast.render(q, X), slow.render(q, X)
        assert np.array_equal(a.image, b.image)
        np.testing.assert_allclose(a.edges_pixel, b.edges_pixel, rtol=0.0, atol=1e-12)


def test_solids_equal_robot_solids():
    r = Renderer(PARAMS)
    rng = np.random.default_rng(10)
    for X in random_poses(PARAMS, 60, rng):
        q = igm(PARAMS.robot, X)
        got, want = r._solids(q, X), robot_solids(PARAMS, q, X, r.appearance, r._outlines)
        for name in ("legs", "arms", "crossbars", "rod"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert all(np.array_equal(a, b) for a, b in zip(got.plates, want.plates, strict=True))
        assert got.tool_angle == want.tool_angle
