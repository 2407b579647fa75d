"""The robot's other parts predicted in the image, and the sites' weights near them (par4_vision.occluders)."""

from __future__ import annotations

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import arm_ends, ball_joint_centres, igm, leg_ends, motor_points
from par4_vision.evaluation import score_edges
from par4_vision.occluders import part_segments, projected_parts, site_weights
from par4_vision.prediction import PosePredictor, predict_from_pose

_LEGS = np.repeat(np.arange(4, dtype=np.int64), 2)


def _vertical_sites(x: float, y0: float, y1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """One edge's feet (1, 2, 2) from (x, y0) to (x, y1) and n site fractions."""
    return np.array([[[x, y0], [x, y1]]]), np.linspace(0.0, 1.0, n)


def _weights(feet, t, ends, half, own=-1, margin=2.0, ramp=4.0) -> np.ndarray:
    return site_weights(feet, t, np.array([own], dtype=np.int64), ends, half, np.ones(len(ends), dtype=bool),
                        margin, ramp)[0]  # fmt: skip


def test_weight_is_zero_on_a_part_one_beyond_the_ramp_and_smooth_between() -> None:
    feet, t = _vertical_sites(100.0, 60.0, 140.0, 321)  # sites every 0.25 px across a horizontal part at v = 100
    y = 60.0 + 80.0 * t
    ends, half = np.array([[[0.0, 100.0], [200.0, 100.0]]]), np.array([[3.0, 3.0]])
    w = _weights(feet, t, ends, half)
    d = np.abs(y - 100.0) - 3.0  # from the part's outline
    assert np.all(w[d <= 2.0] == 0.0)  # on the part, and within the margin
    assert np.all(w[d >= 6.0] == 1.0)
    between = (d > 2.0) & (d < 6.0)
    assert np.all((w[between] > 0.0) & (w[between] < 1.0))
    x = (d[between] - 2.0) / 4.0
    np.testing.assert_allclose(w[between], x * x * (3.0 - 2.0 * x), atol=1e-12)
    assert np.max(np.abs(np.diff(w))) <= 1.5 * 0.25 / 4.0 + 1e-12  # the smoothstep's largest slope, 1.5 / ramp


def test_a_leg_is_not_its_own_occluder_and_the_half_width_follows_the_axis() -> None:
    feet, t = _vertical_sites(100.0, 60.0, 140.0, 81)
    ends = np.array([[[0.0, 100.0], [200.0, 100.0]]])
    assert np.all(_weights(feet, t, ends, np.array([[3.0, 3.0]]), own=0) == 1.0)
    # the half-width 0 at u = 0, 10 px at u = 200: 5 px where the sites cross (u = 100)
    w = _weights(feet, t, ends, np.array([[0.0, 10.0]]), margin=0.0, ramp=1.0)
    y = 60.0 + 80.0 * t
    assert np.all(w[np.abs(y - 100.0) <= 5.0] == 0.0) and np.all(w[np.abs(y - 100.0) >= 6.0] == 1.0)


def test_parts_are_the_models_axes_in_the_camera_frame(params) -> None:
    robot, cam = params.robot, CameraModel(params.camera)
    X = np.array([0.05, -0.08, -0.85, np.radians(17.0)])
    q = igm(robot, X)
    parts, radius = part_segments(robot, q, X, cam.cRb, cam.ctb)
    A, B = leg_ends(robot, q, X)
    to_c = cam.to_camera
    np.testing.assert_allclose(parts[:4], to_c(np.stack((A[:, 1], B[:, 1]), axis=1)), atol=1e-12)  # twin legs
    np.testing.assert_allclose(parts[4:8], to_c(np.stack((motor_points(robot), arm_ends(robot, q)), axis=1)),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(parts[8:12], to_c(np.stack((A[:, 0], A[:, 1]), axis=1)), atol=1e-12)  # crossbars
    joints = set(map(tuple, np.round(to_c(B.reshape(8, 3)), 12)))
    assert all(tuple(p) in joints for p in np.round(parts[12:24].reshape(-1, 3), 12))  # nacelle: ball joints
    B_c = ball_joint_centres(robot, X)
    np.testing.assert_allclose(parts[24], to_c(np.stack((X[:3], B_c[0] - robot.b[0]))), atol=1e-12)  # rod C4 C1
    assert np.all(radius[:4] == robot.leg_radius) and np.all(np.isnan(radius[4:]))
    # the predictor's prediction carries the same parts as predict_from_pose
    p, ref = PosePredictor(params).predict(q), predict_from_pose(params, X, q)
    np.testing.assert_allclose(p.parts[0], ref.parts[0], atol=1e-9)
    np.testing.assert_allclose(p.parts[0], parts, atol=1e-9)
    ends, half, ok = projected_parts(cam.K, ref.axis_ends, ref.radius, *ref.parts, 0.015)
    assert ok.all()
    np.testing.assert_allclose(ends[:4], ref.ends, atol=1e-9)  # the observed legs first, at their axis ends
    fx = params.camera.fx
    np.testing.assert_allclose(half[4], fx * robot.leg_radius / parts[0, :, 2], rtol=1e-9)  # a twin leg: R
    np.testing.assert_allclose(half[8], fx * 0.015 / parts[4, :, 2], rtol=1e-9)  # an arm: the size assumed


# Goal pose of pair 0 of benchmarks/convergence.py: leg 2 runs along its own arm, leg 1 crosses it.
_CROSSED = np.array([-0.14706453621166235, -0.00807332754628354, -0.832165245208116, 0.40631128191287114])


def _outline_distance(points: np.ndarray, occluders, legs: np.ndarray) -> np.ndarray:
    """Distance [px] of points (E, M, 2) to the nearest outline of a part other than each edge's own
    leg (numpy: the distance to the axis segment less the half-width there)."""
    ends, half, ok = occluders
    a, ab = ends[:, 0], ends[:, 1] - ends[:, 0]  # (N, 2)
    p = points[:, :, None, :] - a  # (E, M, N, 2)
    t = np.clip((p * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(p - t[..., None] * ab, axis=-1) - (half[:, 0] + t * (half[:, 1] - half[:, 0]))
    skip = ~ok[None, :] | (np.arange(len(ends))[None, :] == legs[:, None])  # (E, N)
    return np.where(skip[:, None, :], np.inf, d).min(axis=-1)


def test_sites_on_and_near_other_parts_are_left_out_of_the_fit(params, scene) -> None:
    """Edges 1, 2 of leg 1 and edge 1 of leg 2 keep enough sites away from the parts to be weighted;
    edge 2 of leg 2, along its own arm, would keep too few: its weights blend into the plain fit's.
    On the plain sites (``row_blend``, ``contrast_ramp`` off), where the weights were measured."""
    from par4_vision.tracker import SampleState, Tracker, TrackerConfig

    cam = params.camera
    frame = scene.frame(_CROSSED)
    prediction = PosePredictor(params).predict(frame.q)
    occ = projected_parts(cam.K, prediction.axis_ends, prediction.radius, *prediction.parts, 0.015)
    kept, error, lines = {}, {}, {}
    for ramp in (0.0, 4.0):
        trk = Tracker(cam.K, cam.width, cam.height, TrackerConfig(part_ramp=ramp, part_margin=2.0, row_blend=False,
                                                                contrast_ramp=0.0),
                      diagnostics=True)  # fmt: skip
        edges = trk.track(frame.res.image, prediction)
        assert edges.valid.all()
        d = _outline_distance(edges.samples.reshape(8, -1, 2), occ, _LEGS)
        kept[ramp] = [d[e][edges.sample_state.reshape(8, -1)[e] == SampleState.KEPT] for e in range(8)]
        r = frame.res
        error[ramp] = score_edges(edges, r.edges_pixel, r.segments, r.visible, frame.all_edges).max.ravel()  # [px]
        lines[ramp] = edges.normal_pixel.reshape(8, 3)
    weighted = [0, 1, 2]
    assert sum(np.sum(kept[0.0][e] < 0.0) for e in weighted) >= 12  # unweighted, sites on parts are fitted
    assert min(kept[4.0][e].min() for e in weighted) > 2.0 - 0.2  # none within the margin (sites 0.2 px from the edge)
    # edge 1 of leg 2, pulled by the arm behind it without the weights, is then as good as the others
    assert error[0.0][2] > 0.05 and error[4.0][2] < 0.01
    assert np.all(error[4.0][weighted] <= error[0.0][weighted] + 0.002)
    np.testing.assert_allclose(lines[4.0][3], lines[0.0][3], atol=1e-9)  # blended into the plain fit
