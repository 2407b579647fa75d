"""The servo's leg geometry and control step on per-leg geometries (drawn worlds used as models)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description import load_params
from par4_description.geometry import arm_frames, random_poses
from par4_description.lines import model_edges
from par4_description.world import draw_world
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.features import leg_geometry
from par4_servo.goal import goal_from_pose

ALL = np.ones((4, 2), dtype=bool)
NOMINAL = load_params()


@pytest.mark.parametrize("seed", [21, 22])
def test_leg_geometry_per_leg_recovers_the_pose(seed):
    p = draw_world(NOMINAL, seed)
    for X in random_poses(p, 10, np.random.default_rng(seed)):
        me = model_edges(p, None, X)
        geom, _, _ = leg_geometry(p, me.q, me.n_c, ALL)
        np.testing.assert_allclose(geom.u_c, me.u_c, rtol=0, atol=1e-12)
        np.testing.assert_allclose(geom.A_c, me.A_c, rtol=0, atol=1e-12)
        np.testing.assert_allclose(geom.y_b, arm_frames(p.robot, me.q)[1], rtol=0, atol=1e-13)
        assert np.allclose(geom.X_meas, X, atol=1e-10)  # x_e and C4 from the measurements, per-leg (seed eqs. 19-22)
        assert geom.closure_error < 1e-12


def test_ideal_servo_converges_with_a_per_leg_model():
    """Model = world = a drawn per-leg geometry: the law's steps, integrated on that geometry,
    bring the edges to the goal (the per-leg D_inv and L_ij are consistent with its FGM)."""
    from par4_description.geometry import fgm

    p = draw_world(NOMINAL, 23)
    c = Controller(p, ServoConfig(), goal_from_pose(p, p.scenarios["general"]))
    X, q = p.start_pose.copy(), model_edges(p, None, p.start_pose).q
    for _ in range(600):
        me = model_edges(p, q, X)
        out = c.step(me.n_c, me.n_p, ALL, q)
        q = q + 0.01 * np.asarray(out.qdot)
        X = fgm(p.robot, q, X)
    assert np.linalg.norm(X[:3] - p.scenarios["general"][:3]) < 1e-5
    assert abs(X[3] - p.scenarios["general"][3]) < 1e-5
