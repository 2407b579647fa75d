"""The vision's pose predictor on per-leg geometries (a drawn world used as the model)."""

from __future__ import annotations

import numpy as np

from par4_description import load_params
from par4_description.geometry import igm
from par4_description.world import draw_world
from par4_vision.prediction import PosePredictor, predict_from_pose


def test_pose_predictor_equals_predict_from_pose_per_leg():
    p = draw_world(load_params(), 31)
    pred = PosePredictor(p)
    start, goal = np.asarray(p.start_pose), np.asarray(p.scenarios["general"])
    for s in np.linspace(0.0, 1.0, 8):
        X = start + s * (goal - start)
        q = igm(p.robot, X)
        got = pred.predict(q)
        ref = predict_from_pose(p, got.X, q)
        assert np.allclose(got.X, X, atol=1e-9)
        assert np.allclose(got.n_pixel, ref.n_pixel, atol=1e-12, rtol=0.0)
        assert np.allclose(got.ends, ref.ends, atol=1e-9, rtol=0.0)
