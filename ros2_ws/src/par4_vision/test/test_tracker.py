"""The tracker on rendered images, against the renderer's ground truth (one file of about 500
lines: every test shares the rendered scenes of its fixtures).

Targets of issue 4 asserted where they hold with margin on these seeded poses (the benchmark
measures them on more): line error RMS <= 0.1 px without noise, <= 0.25 px with sigma = 8 noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from par4_description.geometry import igm
from par4_description.params import load_params
from par4_sim.render import Renderer, RenderOptions
from par4_vision.config import TrackerConfig
from par4_vision.edges import EdgeStatus
from par4_vision.evaluation import score_edges
from par4_vision.prediction import PosePredictor, Prediction, predict_from_joints, predict_from_pose
from par4_vision.tracker import Tracker


def _tracker(params, **kw) -> Tracker:
    return Tracker(params.camera.K, params.camera.width, params.camera.height, **kw)


def _score(es, frame):
    r = frame.res
    return score_edges(es, r.edges_pixel, r.segments, r.visible, frame.all_edges)


def _shifted(pred: Prediction, shift_px, angle_deg: float = 0.0) -> Prediction:
    """The prediction moved in the image: rotated by angle about the middle of each leg, then shifted."""
    lines = pred.n_pixel / np.linalg.norm(pred.n_pixel[..., :2], axis=-1, keepdims=True)
    ends = pred.ends.copy()
    a = np.radians(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    out_l = np.empty_like(lines)
    for i in range(4):
        c = ends[i].mean(axis=0)
        for j in range(2):
            n = R @ lines[i, j, :2]
            p = c - (lines[i, j, :2] @ c + lines[i, j, 2]) * lines[i, j, :2]  # a point of the line
            p = c + R @ (p - c) + shift_px
            out_l[i, j] = [n[0], n[1], -(n @ p)]
        ends[i] = c + (ends[i] - c) @ R.T + shift_px
    return dataclasses.replace(pred, n_pixel=out_l, ends=ends)


@pytest.mark.parametrize("noise, target", [(False, 0.1), (True, 0.25)])
def test_accuracy_against_ground_truth(params, scene, noise, target):
    rms, worst = [], 0.0
    for X in scene.poses(12):
        f = scene.frame(X, noise)
        tr = _tracker(params)
        pred = predict_from_joints(params, f.q)  # the pose by the FGM from the start pose
        es = tr.track(f.res.image, pred)
        for _ in range(2):  # and while tracking (fresh noise each frame)
            f2 = scene.frame(X, noise)
            es = tr.track(f2.res.image, pred)
        sc = _score(es, f2)
        assert not sc.wrong.any()
        # Every visible edge found (a leg seen nearly end-on could be refused, not these poses),
        # but for a leg whose direction the noise turned beyond the closure check (about 1 %)
        dropped = sc.visible & ~sc.scored
        assert np.all(es.status[dropped] == int(EdgeStatus.JOINTS_DISAGREE)), (X, es.status)
        assert dropped.sum() <= (2 if noise else 0), (X, es.status)
        rms += list(sc.rms[sc.scored])
        worst = max(worst, float(np.nanmax(sc.max)))
    total = float(np.sqrt(np.mean(np.square(rms))))
    assert total <= target * 0.8, total  # measured about 0.06 px (no noise) and 0.04 px (noise)
    assert worst < 0.6


def test_labels_orientation_and_camera_normals(params, scene):
    f = scene.frame(params.scenarios["general"], noise=True)
    tr = _tracker(params)
    es = tr.track(f.res.image, predict_from_pose(params, f.X))
    assert es.valid.all()
    K = params.camera.K
    for i in range(4):
        for j in range(2):
            p, t = es.normal_pixel[i, j], f.res.edges_pixel[i, j]
            assert np.linalg.norm(p) == pytest.approx(1.0)
            # Same side convention and label as the truth: the 2D normals agree (a swap of the two
            # edges, or a flip, would make them opposite).
            n2, t2 = p[:2] / np.linalg.norm(p[:2]), t[:2] / np.linalg.norm(t[:2])
            assert n2 @ t2 > 0.9999
            c = es.normal_camera[i, j]
            assert np.allclose(c, K.T @ p / np.linalg.norm(K.T @ p))
            assert c @ f.res.edges_camera[i, j] > 0.99995  # within ~10 mrad
        # Interior on the negative side of both edges: the axis middle of the true leg.
        mid = np.mean(f.res.segments[i], axis=(0, 1))
        assert all(es.normal_pixel[i, j] @ np.append(mid, 1.0) < 0.0 for j in range(2))
        # Label rule: c_n . (a x b) > 0 for edge 1 (a, b: normalised projections of A_i1, B_i1).
        pred = predict_from_pose(params, f.X)
        a, b = (np.linalg.inv(K) @ np.append(pred.ends[i, k], 1.0) for k in range(2))
        assert es.normal_camera[i, 0] @ np.cross(a, b) > 0.0 > es.normal_camera[i, 1] @ np.cross(a, b)
    assert np.all(es.status == int(EdgeStatus.OK)) and np.all(es.num_samples >= TrackerConfig().min_samples)
    assert np.all((es.residual > 0.0) & (es.residual < 0.5))


@pytest.mark.parametrize("shift, angle", [((12.0, 0.0), 0.0), ((0.0, -12.0), 2.0), ((9.0, 9.0), -2.5)])
def test_initialisation_locks_onto_the_leg_despite_a_prediction_error(params, scene, shift, angle):
    """Prediction 12 px and a few degrees off (a calibration error), twin legs ~40-60 px away."""
    f = scene.frame(params.start_pose, noise=True)
    pred = _shifted(predict_from_pose(params, f.X), np.array(shift), angle)
    tr = _tracker(params, config=TrackerConfig(max_prediction_gap=30.0))
    es = tr.track(f.res.image, pred)
    sc = _score(es, f)
    assert es.valid.all() and not sc.wrong.any(), es.status
    assert np.nanmax(sc.rms) < 0.3
    # It keeps tracking with the same (offset) prediction: no re-initialisation.
    es = tr.track(scene.frame(params.start_pose, noise=True).res.image, pred)
    assert es.valid.all() and not es.initialised.any()


def test_no_twin_leg_over_the_seed_trajectories(params, scene):
    start = np.asarray(params.start_pose)
    for name in ("rotation", "general"):
        goal = np.asarray(params.scenarios[name])
        tr = _tracker(params)
        from par4_vision.prediction import PosePredictor

        predictor = PosePredictor(params)
        lost = 0
        for s in np.linspace(0.0, 1.0, 25):
            f = scene.frame(start + s * (goal - start), noise=True)
            es = tr.track(f.res.image, predictor.predict(f.q))
            sc = _score(es, f)
            # a visible leg may be dropped only by the closure check (noise turns the leg direction
            # from its edges; about 1 % of the legs at sigma 8), never be wrong
            dropped = f.res.visible & ~sc.scored
            assert not sc.wrong.any(), (name, s, es.status)
            assert np.all(es.status[dropped] == int(EdgeStatus.JOINTS_DISAGREE)), (name, s, es.status)
            lost += int(dropped.sum())
            assert np.nanmax(sc.rms) < 0.3
        assert lost <= 4, lost


def _paint_over_leg(image: np.ndarray, frame, leg: int, grey: int = 50) -> np.ndarray:
    """The image with leg ``leg`` (0-based) and a 4 px margin painted over at the background grey."""
    out = image.copy()
    seg = frame.res.segments[leg]
    ends = frame.res.edges_pixel[leg]
    del ends
    v, u = np.mgrid[0 : out.shape[0], 0 : out.shape[1]]
    a, b = seg[:, 0].mean(axis=0), seg[:, 1].mean(axis=0)  # axis ends of the visible piece
    d = b - a
    t = ((u - a[0]) * d[0] + (v - a[1]) * d[1]) / (d @ d)
    dist = np.abs((u - a[0]) * d[1] - (v - a[1]) * d[0]) / np.linalg.norm(d)
    out[(t > -0.3) & (t < 1.3) & (dist < 12.0)] = grey
    return out


def test_a_hidden_leg_is_invalid_and_reinitialised_when_it_comes_back(params, scene):
    f = scene.frame(params.start_pose, noise=True)
    pred = predict_from_pose(params, f.X)
    tr = _tracker(params)
    assert tr.track(f.res.image, pred).valid.all()
    hidden = _paint_over_leg(f.res.image, f, leg=1)
    for _ in range(3):
        es = tr.track(hidden, pred)
        assert not es.valid[1].any() and es.valid[[0, 2, 3]].all()
        assert set(es.status[1]) <= {int(s) for s in (EdgeStatus.NOT_FOUND, EdgeStatus.TOO_FEW_SAMPLES)}
        assert not tr.tracking[1]
        assert np.all(es.normal_pixel[1] == 0.0) and np.all(np.isfinite(es.residual))
    back = tr.track(scene.frame(params.start_pose, noise=True).res.image, pred)
    assert back.valid.all() and back.initialised[1] and not back.initialised[[0, 2, 3]].any()
    sc = _score(back, f)
    assert not sc.wrong.any() and np.nanmax(sc.rms) < 0.3


def test_half_hidden_edge_does_not_give_a_wrong_line(params, scene):
    """A bright bar painted across a leg (like the sim's distractor): the leg stays right or goes invalid."""
    f = scene.frame(params.start_pose, noise=True)
    pred = predict_from_pose(params, f.X)
    tr = _tracker(params)
    tr.track(f.res.image, pred)
    img = f.res.image.copy()
    seg = f.res.segments[0, 0]
    c = seg.mean(axis=0).astype(int)
    img[c[1] - 6 : c[1] + 6, c[0] - 40 : c[0] + 40] = 200
    es = tr.track(img, pred)
    sc = _score(es, f)
    assert not sc.wrong.any()
    assert np.all(np.where(sc.scored, sc.rms, 0.0) < 0.5)


def test_tracking_without_prediction_and_no_init_without_one(params, scene):
    f = scene.frame(params.start_pose)
    tr = _tracker(params)
    es = tr.track(f.res.image)  # nothing to start from
    assert not es.valid.any() and np.all(es.status == int(EdgeStatus.NO_PREDICTION))
    tr.track(f.res.image, predict_from_pose(params, f.X))
    X = np.asarray(params.start_pose) + np.array([0.002, -0.001, 0.001, np.radians(0.3)])
    for k in range(5):  # small motions, no prediction: plain frame-to-frame tracking
        f2 = scene.frame(np.asarray(params.start_pose) + (k + 1) / 5 * (X - params.start_pose))
        es = tr.track(f2.res.image)
        sc = _score(es, f2)
        assert es.valid.all() and not sc.wrong.any() and np.nanmax(sc.rms) < 0.2


@pytest.mark.parametrize("cx", [-60.0, 60.0])
def test_a_leg_outside_the_image_is_reported_invalid(cx):
    """The principal point moved so that the robot is seen off-centre: some legs leave the image."""
    from par4_description.geometry import igm
    from par4_vision.evaluation import all_leg_edges

    params = load_params(overrides={"camera.cx": cx})
    X = np.asarray(params.start_pose)
    q = igm(params.robot, X)
    res = Renderer(params).render(q, X)
    tr = Tracker(params.camera.K, params.camera.width, params.camera.height)
    es = tr.track(res.image, predict_from_pose(params, X, q))
    gone = res.visible_fraction.max(axis=1) < 0.05
    assert gone.any(), "the test needs a leg outside the image"
    for i in np.flatnonzero(gone):
        assert not es.valid[i].any() and np.all(es.status[i] == int(EdgeStatus.OUT_OF_IMAGE))
    # The others: mostly visible ones tracked, partly visible ones right or invalid, never wrong.
    sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_leg_edges(params, q, X))
    assert not sc.wrong.any() and np.all(np.where(sc.scored, sc.rms, 0.0) < 0.3)
    assert np.all(es.valid[res.visible_fraction.min(axis=1) > 0.5])


@pytest.mark.parametrize(
    "image, reason",
    [
        (np.zeros((479, 640), np.uint8), "size"),
        (np.zeros((480, 640, 3), np.uint8), "channels"),
        (np.zeros((480, 640), np.int32), "type"),
        (np.full((480, 640), np.nan, np.float32), "nan"),
    ],
)
def test_bad_images_give_invalid_edges(params, scene, image, reason):
    f = scene.frame(params.start_pose)
    pred = predict_from_pose(params, f.X)
    tr = _tracker(params)
    assert tr.track(f.res.image, pred).valid.all()
    es = tr.track(image, pred)
    assert not es.valid.any() and np.all(es.status == int(EdgeStatus.BAD_IMAGE)), reason
    assert np.all(es.normal_pixel == 0.0) and np.all(np.isfinite(es.residual))
    assert not tr.tracking.any()
    assert tr.track(f.res.image, pred).valid.all()  # and it recovers on the next good image


@pytest.mark.parametrize("grey", [0, 255, 128])
def test_uniform_frames_give_invalid_edges(params, scene, grey):
    f = scene.frame(params.start_pose)
    pred = predict_from_pose(params, f.X)
    tr = _tracker(params)
    tr.track(f.res.image, pred)
    es = tr.track(np.full((480, 640), grey, np.uint8), pred)
    assert not es.valid.any()
    assert set(es.status.ravel()) <= {int(EdgeStatus.NOT_FOUND), int(EdgeStatus.TOO_FEW_SAMPLES)}
    for arr in (es.normal_pixel, es.normal_camera, es.residual):
        assert np.all(np.isfinite(arr))


def test_other_image_types(params, scene):
    f = scene.frame(params.start_pose, noise=True)
    pred = predict_from_pose(params, f.X)
    ref = _tracker(params).track(f.res.image, pred)
    for img in (f.res.image.astype(np.uint16) * 256, f.res.image.astype(np.float32), f.res.image.astype(float)):
        es = _tracker(params).track(img, pred)
        assert es.valid.all()
        assert np.allclose(es.normal_pixel, ref.normal_pixel, atol=1e-6)


def test_diagnostics_report_the_sites(params, scene):
    f = scene.frame(params.start_pose, noise=True)
    tr = _tracker(params, diagnostics=True)
    es = tr.track(f.res.image, predict_from_pose(params, f.X))
    M = TrackerConfig().samples_per_edge
    assert es.samples.shape == (4, 2, M, 2) and es.sample_state.shape == (4, 2, M)
    assert np.all((es.sample_state == 0).sum(axis=-1) == es.num_samples)
    assert _tracker(params).track(f.res.image, predict_from_pose(params, f.X)).samples is None


def test_config_validation():
    with pytest.raises(ValueError, match="search_range"):
        TrackerConfig(search_range=0.0)
    with pytest.raises(ValueError, match="samples_per_edge"):
        TrackerConfig(samples_per_edge=2.5)
    with pytest.raises(ValueError, match="min_samples"):
        TrackerConfig(samples_per_edge=10, min_samples=20)
    with pytest.raises(ValueError, match="end_margin"):
        TrackerConfig(end_margin=0.6)
    with pytest.raises(ValueError, match="finite"):
        TrackerConfig(max_residual=float("nan"))
    with pytest.raises(ValueError, match="camera matrix"):
        Tracker(np.eye(2), 640, 480)


def test_reused_prediction_object_tracks_like_a_fresh_copy(params, scene):
    """The tracker keeps its per-prediction work for the same Prediction object (joints unchanged):
    the edges are those of a fresh, equal prediction every frame."""
    start, goal = np.asarray(params.start_pose), np.asarray(params.scenarios["rotation"])
    frames = [scene.frame(start + s * (goal - start), noise=True) for s in (0.0, 0.0, 0.0, 0.02, 0.02)]
    same, fresh = _tracker(params), _tracker(params)
    pred = None
    for k, f in enumerate(frames):
        if k in (0, 3):
            pred = predict_from_joints(params, f.q)
        a = same.track(f.res.image, pred)
        b = fresh.track(f.res.image, dataclasses.replace(pred))
        for name in ("normal_pixel", "normal_camera", "residual", "num_samples", "valid", "status", "segments"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.valid.all()


def _line_gap(a, b, segments) -> np.ndarray:
    """(4, 2) largest distance between the lines a and b (pixel (4, 2, 3)) over ``segments`` [px]."""
    out = np.zeros((4, 2))
    for i in range(4):
        for j in range(2):
            if not (np.any(a[i, j, :2]) and np.any(b[i, j, :2])):  # an invalid edge (zeros): not compared
                continue
            pts = np.concatenate((segments[i, j], np.ones((2, 1))), axis=1)
            la = a[i, j] / np.linalg.norm(a[i, j, :2])
            lb = b[i, j] / np.linalg.norm(b[i, j, :2])
            out[i, j] = np.abs(pts @ la - pts @ lb).max()
    return out


@pytest.mark.parametrize("noise, tol, refine, blend", [(0.0, 0.01, False, False), (8.0, 0.05, False, False),
                                                     (0.0, 0.01, True, False), (0.0, 0.01, False, True)])
def test_lines_do_not_depend_on_the_approach(params, scene, noise, tol, refine, blend):
    """Issue 19: after any approach, the lines found in an image are those of a fresh
    initialisation on the same image, within 0.01 px without noise (a goal taught from a fresh
    start is then the goal reached). Random goals, each approached from a random start over 40
    frames. With sigma 8 noise a site can still pick another peak from another search origin: 1 edge
    in 252 measured beyond 0.01 px (0.015 px). The same with the coverage refinement (``refine``)
    and with the sites interpolated between rows (``row_blend``)."""
    config = TrackerConfig(refine=refine, row_blend=blend)
    rng = np.random.default_rng(19)
    renderer = Renderer(params, RenderOptions(noise_sigma=noise, seed=19))
    predictor = PosePredictor(params)
    worst = 0.0
    for goal in scene.poses(6, seed=19):
        start = goal + np.r_[rng.uniform(-0.03, 0.03, 3), np.radians(rng.uniform(-8.0, 8.0))]
        tr = _tracker(params, config=config)
        for s in np.linspace(0.0, 1.0, 40):
            X = start + (1.0 - (1.0 - s) ** 2) * (goal - start)
            q = igm(params.robot, X)
            tracked = tr.track(renderer.render(q, X).image, predictor.predict(q))
        q = igm(params.robot, goal)
        image = renderer.render(q, goal).image
        tracked = tr.track(image, predictor.predict(q))
        fresh = _tracker(params, config=config).track(image, predict_from_joints(params, q))
        assert np.array_equal(tracked.valid, fresh.valid)
        assert fresh.valid.sum() >= 6
        gap = _line_gap(tracked.normal_pixel, fresh.normal_pixel, fresh.segments)[fresh.valid]
        worst = max(worst, float(gap.max(initial=0.0)))
    assert worst <= tol, worst


def test_row_blend_lines_move_continuously_with_the_prediction(params, scene):
    """``row_blend``: on one image, a prediction moved in steps of a twentieth of a pixel moves the
    sites across row boundaries. Without the blend a site jumping to another row turns its line
    (measured: 0.002-0.017 px per step on 10 of the 32 edges of these poses); with it the lines move
    by at most 0.0015 px per step but on the two edges of one leg (0.012 and 0.0024 px: a site's
    state changing, which the blend does not smooth), and they are as accurate against the truth as
    the plain sites'."""
    worst = {False: [], True: []}
    for X in scene.poses(4, seed=3):
        f = scene.frame(X)
        pred0 = predict_from_joints(params, f.q)
        for blend in (False, True):
            tr = _tracker(params, config=TrackerConfig(row_blend=blend))
            prev, w = None, np.zeros((4, 2))
            for k in range(12):
                pred = _shifted(pred0, (0.0, 0.05 * k))
                for _ in range(2):
                    es = tr.track(f.res.image, pred)
                if blend:
                    sc = _score(es, f)
                    assert not sc.wrong.any()
                    assert float(np.sqrt(np.mean(np.square(sc.rms[sc.scored])))) <= 0.08
                if prev is not None:
                    both = es.valid & prev.valid
                    w = np.maximum(w, np.where(both, _line_gap(es.normal_pixel, prev.normal_pixel, es.segments), 0.0))
                prev = es
            worst[blend] += list(w.ravel())
    plain, blended = np.array(worst[False]), np.array(worst[True])
    assert np.sum(plain > 0.002) >= 6, plain
    assert np.sum(blended > 0.002) <= 2, blended
    assert blended.sum() < 0.5 * plain.sum(), (blended, plain)


def test_edges_on_the_leg_fit_the_joints(params, scene):
    """On the leg the edges pass R from the arm end and close the chain: measured within the
    defaults (arm end 0.5 mm, 40 mm allowed; closure median about 10 mm, at most 28 mm or what the
    noise of the frame explains, noise sigma 8)."""
    from par4_vision.consistency import camera_normals, closure_sigma, joint_consistency

    cfg = TrackerConfig()
    arms, closures = [], []
    for X in scene.poses(10, seed=5):
        f = scene.frame(X, noise=True)
        pred = predict_from_joints(params, f.q)
        es = _tracker(params).track(f.res.image, pred)
        assert es.valid.all(), es.status
        arm, closure = joint_consistency(camera_normals(es.normal_pixel, params.camera.K), pred.axis_ends, pred.radius)
        arms.append(arm.max())
        closures.append(closure.max())
        sigma = closure_sigma(es.normal_pixel, es.segments, es.residual, es.num_samples, params.camera.K,
                              pred.axis_ends)
        assert np.all(closure <= np.maximum(cfg.max_closure_error, cfg.closure_sigmas * sigma)), (closure, sigma)
        # the model's own edges fit exactly (seed eqs. 4, 6)
        arm0, closure0 = joint_consistency(
            camera_normals(pred.n_pixel, params.camera.K), pred.axis_ends, pred.radius
        )
        assert arm0.max() < 1e-9 and closure0.max() < 1e-9
    assert max(arms) < 0.005 and np.median(closures) < 0.015, (max(arms), closures)


def test_a_lock_on_the_twin_leg_is_never_published_valid(params, scene):
    """Issue 19: the image prediction put on the twin leg i2 (the tracker then locks onto it: same
    width and direction in the image) while the joints say leg i1 -> the pair of edges misses the arm
    end by about H = 0.1 m, and the leg is reported JOINTS_DISAGREE, never valid."""
    from par4_description.camera import CameraModel
    from par4_description.geometry import leg_ends

    X = np.asarray(params.start_pose, dtype=float)
    f = scene.frame(X)
    pred = predict_from_joints(params, f.q)
    A, B = leg_ends(params.robot, f.q, X)
    cam = CameraModel(params.camera)
    twin_ends = cam.project(cam.to_camera(np.stack((A[:, 1], B[:, 1]), axis=1)))
    twin = dataclasses.replace(pred, n_pixel=f.all_edges[:, 1], ends=twin_ends)
    tr = _tracker(params, diagnostics=False)
    for _ in range(3):
        es = tr.track(f.res.image, twin)
        assert not es.valid.any(), es.status
        assert (es.status == int(EdgeStatus.JOINTS_DISAGREE)).all(), es.status
    # without the axis ends (no joint check) the same prediction gives valid edges on the twins:
    # what the check prevents
    es = _tracker(params).track(f.res.image, dataclasses.replace(twin, axis_ends=None))
    assert es.valid.sum() >= 6
    # and with the right prediction the legs come back at once
    assert tr.track(f.res.image, pred).valid.all()


class _Lens:
    """Images through a plumb_bob lens D: rendered S times finer with the pinhole renderer, warped by
    the distortion there (cv2.remap at the undistorted place of every distorted pixel), then averaged
    down S x S (anti-aliased like the renderer's own edges)."""

    def __init__(self, params, D, S: int = 4) -> None:
        from par4_description.distortion import undistort

        cam = params.camera
        K = np.asarray(cam.K)
        big = load_params(overrides={
            "camera.width": cam.width * S, "camera.height": cam.height * S, "camera.fx": K[0, 0] * S,
            "camera.fy": K[1, 1] * S, "camera.cx": K[0, 2] * S + (S - 1) / 2, "camera.cy": K[1, 2] * S + (S - 1) / 2,
        })
        Kb = np.asarray(big.camera.K)
        self.renderer = Renderer(big, RenderOptions(noise_sigma=0.0))
        self.size = (cam.width, cam.height)
        v, u = np.mgrid[0 : cam.height * S, 0 : cam.width * S].astype(float)
        und = undistort(np.stack(((u - Kb[0, 2]) / Kb[0, 0], (v - Kb[1, 2]) / Kb[1, 1]), axis=-1), D)
        self.mx = (und[..., 0] * Kb[0, 0] + Kb[0, 2]).astype(np.float32)
        self.my = (und[..., 1] * Kb[1, 1] + Kb[1, 2]).astype(np.float32)

    def render(self, q, X) -> np.ndarray:
        import cv2

        image = cv2.remap(self.renderer.render(q, X).image, self.mx, self.my, cv2.INTER_LINEAR)
        return cv2.resize(image, self.size, interpolation=cv2.INTER_AREA)


def test_lens_distortion_is_undone_before_the_fit(params, scene):
    """Issue 13: k1 = -0.05 in the world and the model: line error RMS within 0.1 px (measured
    0.029 px on 15 poses, 0.031 px for the same renders without distortion); the vision ignoring the
    distortion is off by 0.14 px RMS, 0.54 px at worst. Published normals are the undistorted lines."""
    D = np.array([-0.05, 0.0, 0.0, 0.0, 0.0])
    rms_with, rms_without = [], []
    lens = _Lens(params, D)
    for X in scene.poses(4, seed=8):
        f = scene.frame(X)
        image = lens.render(f.q, X)
        pred = predict_from_joints(params, f.q)
        for D_model, out in ((D, rms_with), (None, rms_without)):
            tr = _tracker(params, distortion=D_model)
            tr.track(image, pred)
            es = tr.track(image, pred)
            sc = _score(es, f)
            assert not sc.wrong.any() and np.all(sc.scored == sc.visible), es.status
            out += list(sc.rms[sc.scored])
    with_d, without_d = (float(np.sqrt(np.mean(np.square(r)))) for r in (rms_with, rms_without))
    assert with_d < 0.06, with_d
    assert without_d > 2.0 * with_d, (with_d, without_d)
    with pytest.raises(ValueError, match="plumb_bob"):
        _tracker(params, distortion=[0.1, 0.0])


def test_legs_seen_nearly_end_on_are_tracked(params, scene):
    """Issue 13: forearms whose image is 30-52 px long (4 times their width or less, all reported
    short enough to be taken for degenerate): every edge visible over at least 30 px is valid within 0.3 px or
    invalid, never wrong (measured: 20 of 22 valid, 0.094 px RMS, 0.21 px at worst)."""
    from par4_description.geometry import random_poses

    scene.noisy.reset(seed=2)  # the same noise draws whatever ran before (the scene is shared)
    found = 0
    valid = 0
    for X in random_poses(params, 3000, np.random.default_rng(1), min_axis_distance=0.1):
        length = np.linalg.norm(np.diff(predict_from_pose(params, X).ends, axis=1)[:, 0], axis=1)
        short = (length < 52.0) & (length > 30.0)
        if not short.any():
            continue
        f = scene.frame(X, noise=True)
        pred = predict_from_joints(params, f.q)
        tr = _tracker(params)
        tr.track(f.res.image, pred)
        es = tr.track(scene.frame(X, noise=True).res.image, pred)
        sc = _score(es, f)
        seg = np.linalg.norm(f.res.segments[:, :, 1] - f.res.segments[:, :, 0], axis=-1)
        for i in np.flatnonzero(short):
            for j in range(2):
                if f.res.visible[i, j] and seg[i, j] >= 30.0:
                    found += 1
                    assert not sc.wrong[i, j]
                    if es.valid[i, j]:
                        valid += 1
                        assert sc.max[i, j] < 0.3, (X, i, j, sc.max[i, j])
        if found >= 12:
            break
    assert found >= 12 and valid >= 0.8 * found, (found, valid)


def test_a_leg_whose_direction_misses_the_ball_joint_is_not_published_but_kept(params, scene):
    """Closure check alone (edges at the arm end, direction off): the leg is invalid with
    JOINTS_DISAGREE but stays tracked, not re-initialised frame after frame (the same edges would
    be found)."""
    f = scene.frame(params.start_pose)
    pred = predict_from_joints(params, f.q)
    ends = pred.axis_ends.copy()
    ends[2, 1] += 0.05 * np.cross(ends[2, 1] - ends[2, 0], ends[2, 0]) / np.linalg.norm(
        np.cross(ends[2, 1] - ends[2, 0], ends[2, 0])
    )  # B_31 moved 50 mm across the leg's plane
    off = dataclasses.replace(pred, axis_ends=ends)
    tr = _tracker(params)
    for k in range(3):
        es = tr.track(f.res.image, off)
        assert (es.status[2] == int(EdgeStatus.JOINTS_DISAGREE)).all() and not es.valid[2].any(), es.status
        assert not es.normal_pixel[2].any()
        assert es.valid[[0, 1, 3]].all()
        assert tr.tracking[2] and (k == 0 or not es.initialised[2])
    assert tr.track(f.res.image, pred).valid.all()
