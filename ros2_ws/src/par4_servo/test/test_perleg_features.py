"""The servo's fast leg geometry and control step on per-leg geometries (drawn worlds used as models)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description import load_params
from par4_description.geometry import arm_frames, random_poses
from par4_description.lines import model_edges
from par4_description.world import draw_world
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.features import FastConstants, leg_geometry, leg_geometry_all
from par4_servo.goal import goal_from_pose

ALL = np.ones((4, 2), dtype=bool)
NOMINAL = load_params()


@pytest.mark.parametrize("seed", [21, 22])
def test_fast_leg_geometry_equals_leg_geometry_per_leg(seed):
    p = draw_world(NOMINAL, seed)
    const = FastConstants(p)
    for X in random_poses(p, 10, np.random.default_rng(seed)):
        me = model_edges(p, None, X)
        ref, _, _ = leg_geometry(p, me.q, me.n_c, ALL)
        u_c, u_b, A_c, x_e, y_b, closure = leg_geometry_all(const, me.q, me.n_c)
        y_ref = arm_frames(p.robot, me.q)[1]
        for a, b in ((u_c, ref.u_c), (u_b, ref.u_b), (A_c, ref.A_c), (x_e, ref.x_e), (y_b, y_ref)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
        assert np.allclose(ref.X_meas, X, atol=1e-10)  # x_e and C4 from the measurements, per-leg (seed eqs. 19-22)
        assert closure < 1e-12 and ref.closure_error < 1e-12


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
