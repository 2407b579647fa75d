"""The simulated robot on a per-leg geometry: its FGM truth closes every chain with that leg's values."""

from __future__ import annotations

import numpy as np

from par4_description import fgm, load_params
from par4_description.geometry import fgm_residual, igm, random_poses
from par4_description.world import draw_world
from par4_sim.simulation import Simulation


def test_fast_fgm_agrees_with_the_library_per_leg():
    w = draw_world(load_params(), 41)
    s = Simulation(w, w.start_pose)
    rng = np.random.default_rng(1)
    for X in random_poses(w, 30, rng):
        q = igm(w.robot, X)
        s.X = X + rng.normal(0.0, 1e-3, 4)
        np.testing.assert_allclose(s._fgm(q), fgm(w.robot, q, s.X), atol=1e-10)
        np.testing.assert_allclose(s._fgm(q), X, atol=1e-9)


def test_moving_robot_keeps_its_chains_closed_per_leg():
    w = draw_world(load_params(), 42)
    s = Simulation(w, w.start_pose)
    s.command([0.3, -0.2, 0.1, 0.25])
    for _ in range(50):
        s.step(0.004)
    assert np.abs(fgm_residual(w.robot, s.q, s.X)).max() < 1e-11
    assert np.abs(s.X - w.start_pose).max() > 1e-3
