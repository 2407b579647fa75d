"""The closure's spread from the edges' fit spread (par4_vision.consistency.closure_sigma, on
par4_description.fit_noise), and the tracker's closure check that uses it: noise-explained
closures kept, biased directions refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from par4_description.lines import leg_direction_from_edges
from par4_vision.consistency import camera_normals, closure_sigma, joint_consistency
from par4_vision.edges import EdgeStatus
from par4_vision.prediction import predict_from_joints
from par4_vision.tracker import Tracker


def _closure_vectors(lines: np.ndarray, K: np.ndarray, ends: np.ndarray) -> np.ndarray:
    u = leg_direction_from_edges(camera_normals(lines, K))
    d = ends[..., 1, :] - ends[..., 0, :]
    return np.linalg.norm(d, axis=-1, keepdims=True) * u - d


def _fit(points: np.ndarray) -> np.ndarray:
    """Orthogonal least-squares line (a, b, c), a^2 + b^2 = 1, through points (n, 2)."""
    m = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - m)
    n = vt[1]
    return np.array([n[0], n[1], -(n @ m)])


def test_closure_sigma_matches_monte_carlo_line_fits(params, scene):
    """Sites spread evenly along each edge's segment with Gaussian offsets of RMS r, fitted by least
    squares: the RMS change of the closure vector is what closure_sigma predicts from r, the
    count and the segment."""
    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    es = Tracker(params.camera.K, params.camera.width, params.camera.height).track(f.res.image, pred)
    assert es.valid.all()
    K, ends = params.camera.K, pred.axis_ends
    lines = es.normal_pixel / np.linalg.norm(es.normal_pixel[..., :2], axis=-1, keepdims=True)
    n, r = 48, 0.2
    base = _closure_vectors(lines, K, ends)
    rng = np.random.default_rng(3)
    dev = []
    for _ in range(400):
        fitted = np.empty_like(lines)
        for i in range(4):
            for j in range(2):
                a, b = es.segments[i, j]
                t = np.linspace(0.0, 1.0, n)[:, None]
                pts = a + t * (b - a)
                pts = pts - (pts @ lines[i, j, :2] + lines[i, j, 2])[:, None] * lines[i, j, :2]  # onto the line
                pts = pts + rng.normal(scale=r, size=(n, 1)) * lines[i, j, :2]
                fit = _fit(pts)
                fitted[i, j] = fit if fit[:2] @ lines[i, j, :2] > 0 else -fit
        dev.append(((_closure_vectors(fitted, K, ends) - base) ** 2).sum(axis=-1))
    rms = np.sqrt(np.mean(dev, axis=0))
    # a fit of n points leaves n - 2 degrees of freedom: its RMS residual is r sqrt((n - 2) / n)
    sigma = closure_sigma(lines, es.segments, np.full((4, 2), r * np.sqrt((n - 2) / n)), np.full((4, 2), n), K, ends)
    assert np.all(rms > 1e-4)
    np.testing.assert_allclose(sigma, rms, rtol=0.12)


def test_closure_sigma_is_inf_when_nothing_is_known(params, scene):
    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    es = Tracker(params.camera.K, params.camera.width, params.camera.height).track(f.res.image, pred)
    count = np.full((4, 2), 40)
    count[1, 0] = 2  # a line through 2 points: no spread known
    sigma = closure_sigma(es.normal_pixel, es.segments, np.full((4, 2), 0.1), count, params.camera.K, pred.axis_ends)
    assert np.isinf(sigma[1]) and np.isfinite(sigma[[0, 2, 3]]).all()


@pytest.mark.parametrize("sigmas", [0.0, 6.0])
def test_a_closure_beyond_what_the_noise_explains_is_refused(params, scene, sigmas):
    """A ball joint 50 mm off on a noise-free image (a biased direction, far beyond the few mm the
    fit spread explains) is refused with or without the noise allowance."""
    from par4_vision.config import TrackerConfig

    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    ends = pred.axis_ends.copy()
    across = np.cross(ends[2, 1] - ends[2, 0], ends[2, 0])
    ends[2, 1] += 0.05 * across / np.linalg.norm(across)
    tr = Tracker(params.camera.K, params.camera.width, params.camera.height, TrackerConfig(closure_sigmas=sigmas))
    es = tr.track(f.res.image, dataclasses.replace(pred, axis_ends=ends))
    assert (es.status[2] == int(EdgeStatus.JOINTS_DISAGREE)).all() and es.valid[[0, 1, 3]].all(), es.status


def test_a_closure_the_noise_explains_is_kept(params, scene):
    """A ball joint moved beyond max_closure_error but within closure_sigmas times the spread the
    fit residuals explain: kept with the allowance, refused by the fixed limit alone."""
    from par4_vision.config import TrackerConfig

    f = scene.frame(params.start_pose, True)
    pred = predict_from_joints(params, f.q)
    probe = Tracker(params.camera.K, params.camera.width, params.camera.height)
    es = probe.track(f.res.image, pred)
    sigma = closure_sigma(es.normal_pixel, es.segments, es.residual, es.num_samples, params.camera.K, pred.axis_ends)
    i = int(np.argmax(sigma))
    ends = pred.axis_ends.copy()
    across = np.cross(ends[i, 1] - ends[i, 0], ends[i, 0])
    ends[i, 1] += 3.0 * sigma[i] * across / np.linalg.norm(across)  # 3 sigma off: the noise explains it
    moved = dataclasses.replace(pred, axis_ends=ends)
    _, closure = joint_consistency(camera_normals(es.normal_pixel, params.camera.K), ends, pred.radius)
    cfg = TrackerConfig(max_closure_error=0.7 * closure[i], closure_sigmas=6.0)  # beyond the fixed limit
    assert cfg.max_closure_error < closure[i] < min(cfg.closure_sigmas * sigma[i], 2.0 * cfg.max_closure_error)
    kept = Tracker(params.camera.K, params.camera.width, params.camera.height, cfg).track(f.res.image, moved)
    assert kept.valid[i].all(), kept.status
    fixed = dataclasses.replace(cfg, closure_sigmas=0.0)
    refused = Tracker(params.camera.K, params.camera.width, params.camera.height, fixed).track(f.res.image, moved)
    assert (refused.status[i] == int(EdgeStatus.JOINTS_DISAGREE)).all(), refused.status


@pytest.mark.parametrize("sigmas", [0.0, 1e6])
def test_every_leg_gets_the_allowance(params, scene, sigmas):
    """Legs 1 and 3 40 mm off (beyond 28, within 56): both kept when the spread explains it (the
    servo's closure check allows the same statistic), both refused by the fixed limit alone."""
    from par4_vision.config import TrackerConfig

    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    ends = pred.axis_ends.copy()
    for i in (0, 2):
        across = np.cross(ends[i, 1] - ends[i, 0], ends[i, 0])
        ends[i, 1] += 0.04 * across / np.linalg.norm(across)
    cfg = TrackerConfig(closure_sigmas=sigmas)
    es = Tracker(params.camera.K, params.camera.width, params.camera.height, cfg).track(
        f.res.image, dataclasses.replace(pred, axis_ends=ends))
    if sigmas:
        assert es.valid.all(), es.status
    else:
        assert (es.status[[0, 2]] == int(EdgeStatus.JOINTS_DISAGREE)).all() and es.valid[[1, 3]].all(), es.status


def test_the_noise_allowance_is_at_most_twice_the_fixed_limit(params, scene):
    """Edges whose spread would explain any closure (a huge residual) still cannot pass a ball joint
    more than 2 max_closure_error off: the allowance is capped."""
    from par4_vision.config import TrackerConfig

    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    ends = pred.axis_ends.copy()
    across = np.cross(ends[3, 1] - ends[3, 0], ends[3, 0])
    ends[3, 1] += 0.07 * across / np.linalg.norm(across)  # leg 4, 70 mm: beyond 2 x 28 mm
    moved = dataclasses.replace(pred, axis_ends=ends)
    cfg = TrackerConfig(closure_sigmas=1e6)  # any spread explains it
    es = Tracker(params.camera.K, params.camera.width, params.camera.height, cfg).track(f.res.image, moved)
    assert (es.status[3] == int(EdgeStatus.JOINTS_DISAGREE)).all(), es.status
    cfg = TrackerConfig(closure_sigmas=1e6, max_closure_error=0.05)  # 100 mm allowed: kept
    es = Tracker(params.camera.K, params.camera.width, params.camera.height, cfg).track(f.res.image, moved)
    assert es.valid[3].all(), es.status
