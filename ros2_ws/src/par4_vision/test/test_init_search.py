"""The initialisation tells the observed bar of a parallelogram from its twin (par4_vision.init_search)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description.camera import CameraModel
from par4_description.geometry import leg_ends
from par4_vision.config import TrackerConfig
from par4_vision.init_search import init_search, twin_prediction
from par4_vision.prediction import PosePredictor, predict_from_pose

LEFT, RIGHT = 295.0, 305.0  # the observed bar's silhouettes [px], a vertical band
OFFSET = 50.0  # the twin bar's image offset [px] (+x)


def _band_lines(left: float, right: float) -> np.ndarray:
    """A vertical band's two edges as unit-normal pixel lines, interior on the negative side."""
    return np.array([[-1.0, 0.0, left], [1.0, 0.0, -right]])


def _image() -> np.ndarray:
    """The observed bar (grey 140) and its twin 50 px to the right, brighter (200), on 40."""
    img = np.full((480, 640), 40.0, dtype=np.float32)
    img[:, int(LEFT):int(RIGHT)] = 140.0
    img[:, int(LEFT + OFFSET):int(RIGHT + OFFSET)] = 200.0
    return img


def _locked_at(lines: np.ndarray) -> float:
    """Where the moved prediction's first edge crosses the row v = 240 [px]."""
    n = lines[0, 0]
    return float(-(n[1] * 240.0 + n[2]) / n[0])


@pytest.mark.parametrize("error, offset", [(22.0, OFFSET), (18.0, OFFSET), (-15.0, OFFSET), (11.0, OFFSET - 3.0)])
def test_the_twin_is_not_taken_for_the_bar(error, offset):
    """The prediction ``error`` px off (towards the twin when > 0); the twin is the brighter band and,
    for error > 0, within the search (+-40 px, WORLD_CHECKS'), where the search of the band alone
    takes it; with the pair (the twin predicted ``offset`` px beyond the bar: 3 px short of the truth
    in the last case, as the model's H_i and z_pi can be) the observed bar is found."""
    img = _image()
    cfg = TrackerConfig(init_search_range=40.0)
    pred = _band_lines(LEFT + error, RIGHT + error)[None]
    ends = np.array([[[300.0 + error, 80.0], [300.0 + error, 400.0]]])
    twin = (_band_lines(LEFT + error + offset, RIGHT + error + offset)[None], ends + [offset, 0.0])
    lines, _, found = init_search(img, pred, ends, cfg, twin)
    assert found.all()
    assert _locked_at(lines) == pytest.approx(LEFT, abs=1.0)
    alone, _, found = init_search(img, pred, ends, cfg)
    assert found.all()
    if error > 0.0:  # what the pair changes: the band alone locks onto the twin
        assert _locked_at(alone) == pytest.approx(LEFT + OFFSET, abs=1.0)


def test_without_a_usable_twin_the_search_is_the_band_alone():
    """A twin out of the image, overlapping the bar, or unknown (NaN) gives the band-alone result."""
    img = _image()
    cfg = TrackerConfig(init_search_range=35.0)
    pred = _band_lines(LEFT + 3.0, RIGHT + 3.0)[None]
    ends = np.array([[[303.0, 80.0], [303.0, 400.0]]])
    alone = init_search(img, pred, ends, cfg)
    for shift in (1000.0, 2.0):
        twin = (_band_lines(LEFT + 3.0 + shift, RIGHT + 3.0 + shift)[None], ends + [shift, 0.0])
        out = init_search(img, pred, ends, cfg, twin)
        assert np.allclose(out[0], alone[0]) and np.array_equal(out[2], alone[2])
    out = init_search(img, pred, ends, cfg, (np.full((1, 2, 3), np.nan), np.full((1, 2, 2), np.nan)))
    assert np.allclose(out[0], alone[0])


def test_the_predicted_twin_is_the_renderers_twin(params, scene):
    """Prediction.twin_ends are the other bars' axis ends (A_i2, B_i2), from both predictors, and
    twin_prediction gives the silhouettes the renderer draws for them."""
    X = np.asarray(params.scenarios["general"], dtype=float)
    f = scene.frame(X)
    cam = CameraModel(params.camera)
    A, B = leg_ends(params.robot, f.q, X)
    truth = cam.to_camera(np.stack((A[:, 1], B[:, 1]), axis=1))
    for pred in (predict_from_pose(params, X, f.q), PosePredictor(params).predict(f.q)):
        assert np.allclose(pred.twin_ends, truth, atol=1e-9)
    lines, ends = twin_prediction(truth, params.robot.leg_radius, params.camera.K)
    assert np.allclose(ends, cam.project(truth), atol=1e-6)
    for i in range(4):
        true = f.all_edges[i, 1] / np.linalg.norm(f.all_edges[i, 1, :, :2], axis=-1, keepdims=True)
        for j in range(2):  # each predicted edge is one of the two true ones (labels do not matter)
            assert min(np.abs(lines[i, j] - s * true[k]).max() for k in range(2) for s in (1, -1)) < 1e-6
