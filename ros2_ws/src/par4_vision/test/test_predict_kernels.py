"""The prediction's compiled kernels (par4_vision.predict_kernels) against the library and the numpy form."""

import math

import numpy as np
import pytest

from par4_description.geometry import FGMNotConvergedError, fgm, igm, random_poses
from par4_description.params import load_params
from par4_vision.predict_kernels import edges_at_pose, fgm_newton, joint_errors
from par4_vision.prediction import PosePredictor, predict_from_pose

PARAMS = load_params()


def _skew_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    S = np.zeros((3, 9))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        S[j, 3 * i + k], S[k, 3 * i + j] = 1.0, -1.0
    return ((a @ S).reshape(-1, 3, 3) @ b[:, :, None])[:, :, 0]


def numpy_edges(pp: PosePredictor, q: np.ndarray, X: np.ndarray):
    """The oracle: the edges at (q, X) in numpy, as PosePredictor computed them before the kernel."""
    th = float(X[3])
    cq, sq = np.cos(q)[:, None], np.sin(q)[:, None]
    ends = np.empty((4, 2, 3))
    A, B = ends[:, 0], ends[:, 1]
    np.add(pp._A0, cq * pp._rad, out=A)
    A -= sq * pp._ez
    ye = pp._cRb @ np.array((-math.sin(th), math.cos(th), 0.0))
    np.add(pp._B0, pp._cRb @ X[:3], out=B)
    B += pp._eh[:, None] * ye
    d = B - A
    m = _skew_cross(A, d)
    mm, dd = (m * m).sum(axis=1), (d * d).sum(axis=1)
    R = pp._radius
    n2 = mm / dd
    inv_m = 1.0 / np.sqrt(mm)
    c_nh = (np.sqrt(n2 - R * R) * inv_m)[:, None] * m
    s_w = (R * inv_m / np.sqrt(dd))[:, None] * _skew_cross(d, m)
    n_c = np.stack((c_nh - s_w, -c_nh - s_w), axis=1)
    p = n_c @ pp._K_inv
    p /= np.sqrt((p * p).sum(axis=-1))[..., None]
    h = ends @ pp._KT
    front = ends[..., 2:3] > 0.0
    px = h[..., :2] * (1.0 / np.where(front, h[..., 2:3], 1.0))
    px = np.where(front & np.isfinite(px), px, 0.0)
    return p, px, front[:, :, 0].all(axis=1), ends


@pytest.fixture(scope="module")
def predictor() -> PosePredictor:
    return PosePredictor(PARAMS)


def test_edges_kernel_equals_the_numpy_form(predictor):
    rng = np.random.default_rng(3)
    for X in random_poses(PARAMS, 80, rng):
        q = igm(PARAMS.robot, X)
        p, px, front, ends, ok = edges_at_pose(q, X, predictor._A0, predictor._rad, predictor._ez, predictor._cRb,
                                               predictor._B0, predictor._eh, predictor._radius, predictor._K_inv,
                                               predictor._KT)
        ref = numpy_edges(predictor, q, X)
        assert ok
        for got, want in zip((p, px, ends), (ref[0], ref[1], ref[3]), strict=True):
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(want).max())))
        assert np.array_equal(front, ref[2])


def test_edges_kernel_refuses_an_axis_through_the_camera(predictor):
    X = np.asarray(PARAMS.start_pose, dtype=float)
    A0 = np.zeros((4, 3))  # every axis starts at the camera centre: no edges
    *_, ok = edges_at_pose(np.zeros(4), X, A0, np.zeros((4, 3)), np.zeros((4, 3)), predictor._cRb, predictor._B0,
                           predictor._eh, predictor._radius, predictor._K_inv, predictor._KT)
    assert not ok


@pytest.mark.parametrize("spread", [1e-4, 1e-2, 5e-2])
def test_fgm_kernel_finds_the_library_root(predictor, spread):
    rng = np.random.default_rng(4)
    found = 0
    for X in random_poses(PARAMS, 60, rng):
        q = igm(PARAMS.robot, X)
        X0 = X + rng.normal(0.0, spread, 4)
        try:
            want = fgm(PARAMS.robot, q, X0)
        except FGMNotConvergedError:
            want = None
        root = predictor._root(q, X0)
        if root is X0:  # the kernel handed over: the library iterates from X0 as before
            continue
        found += 1
        got = fgm(PARAMS.robot, q, root)  # accepted at once, checks included
        assert want is not None
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    assert found >= 40


def test_fgm_kernel_hands_over_what_it_cannot_finish():
    r = PARAMS.robot
    base = np.zeros((4, 3))
    eh = np.asarray(r.eps_h, dtype=float)
    fore = np.asarray(r.forearm_lengths, dtype=float)
    k = (fore * fore, 0.5 * (1.0 / fore), 1.0 / fore)
    _, ok = fgm_newton(base, eh, *k, np.array([np.nan, 0.0, 0.0, 0.0]), 1e-12, 50, 1e6)
    assert not ok
    _, ok = fgm_newton(base + 1.0, eh, *k, np.zeros(4), 1e-12, 0, 1e6)  # max_iter 0, not converged
    assert not ok


def test_predictor_equals_library_and_numpy_on_an_approach():
    pp = PosePredictor(PARAMS)
    start, goal = np.asarray(PARAMS.start_pose), np.asarray(PARAMS.scenarios["general"])
    X_prev = None
    for s in np.linspace(0.0, 1.0, 40):
        X = start + s * (goal - start)
        q = igm(PARAMS.robot, X)
        got = pp.predict(q)
        X_ref = fgm(PARAMS.robot, q, start if X_prev is None else X_prev)
        np.testing.assert_allclose(got.X, X_ref, rtol=0.0, atol=1e-12)
        ref = predict_from_pose(PARAMS, got.X, q)
        np.testing.assert_allclose(got.n_pixel, ref.n_pixel, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(got.ends, ref.ends, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(got.axis_ends, ref.axis_ends, rtol=0.0, atol=1e-12)
        X_prev = got.X
    with pytest.raises(FGMNotConvergedError):
        pp.predict(np.radians([200.0, 200.0, 200.0, 200.0]))


def test_joint_errors_kernel_equals_consistency():
    from par4_vision.consistency import camera_normals, joint_consistency

    rng = np.random.default_rng(5)
    K = np.asarray(PARAMS.camera.K, dtype=float)
    pp = PosePredictor(PARAMS)
    for X in random_poses(PARAMS, 40, rng):
        pred = pp.predict(igm(PARAMS.robot, X))
        lines = pred.n_pixel + rng.normal(0.0, 1e-3, (4, 2, 3))  # the tracker's lines: near the model's
        lines[..., :2] /= np.hypot(lines[..., 0], lines[..., 1])[..., None]
        legs = rng.random(4) < 0.75
        arm, closure = joint_errors(lines, K, pred.axis_ends, pred.radius, legs)
        assert np.isnan(arm[~legs]).all() and np.isnan(closure[~legs]).all()
        if legs.any():
            want_arm, want_closure = joint_consistency(camera_normals(lines[legs], K), pred.axis_ends[legs],
                                                       pred.radius)
            np.testing.assert_allclose(arm[legs], want_arm, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(closure[legs], want_closure, rtol=1e-9, atol=1e-15)
    bad = np.full((4, 2, 3), np.nan)
    arm, closure = joint_errors(bad, K, pred.axis_ends, pred.radius, np.ones(4, dtype=bool))
    assert np.isnan(arm).all() and np.isnan(closure).all()  # NaN fails the tracker's checks
