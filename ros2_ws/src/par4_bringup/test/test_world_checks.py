"""`par4 demo --world`'s vision settings (WORLD_CHECKS) against a world unlike the model: a leg the
model predicts far off stays tracked, where the tracker's defaults (for a calibrated model) lose it."""

from __future__ import annotations

import numpy as np
import pytest

from par4_bringup.demo_nodes import WORLD_CHECKS
from par4_bringup.pipeline import PipelineConfig, run_pipeline, taught_edges, teach_goal
from par4_description.camera import CameraModel
from par4_description.geometry import igm
from par4_description.lines import model_edges
from par4_description.params import load_params
from par4_description.world import WorldMagnitudes, draw_world

VISION = {k.removeprefix("tracker."): v for k, v in WORLD_CHECKS["vision"].items()}


@pytest.mark.slow
def test_a_leg_predicted_far_off_stays_tracked():
    """World 2 of the robustness study (k1 = 0): the model predicts leg 1 about 27 px from its true
    edges. With WORLD_CHECKS' 40 px gap it is tracked; with the tracker's defaults (gap 15 px, initial
    search +-20 px) it is re-initialised at every frame, and the initialisation, which tells the bar
    from its twin by the pair (par4_vision.init_search), finds it each time (with the search of the
    band alone the lock went onto another structure at frame 93, and the servo held: x_e needs leg 1;
    docs/results.md, "Robustness to calibration errors")."""
    model = load_params()
    world = draw_world(load_params(), 2, WorldMagnitudes(k1=0.0))
    goal = teach_goal(world, model, model.scenarios["general"], tracker=VISION)
    for tracker in (VISION, {**VISION, "max_prediction_gap": 15.0, "init_search_range": 20.0}):
        cfg = PipelineConfig(duration=110 / 250.0, servo={"max_closure_error": 0.1}, tracker=tracker)
        run = run_pipeline(model, model.start_pose, goal, world=world, config=cfg)
        assert len(run.t) >= 100
        assert run.valid[:, :2].all()  # leg 1's two edges in every frame
        assert np.all(run.error_norm[-10:] < run.error_norm[0])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 16])
def test_a_leg_predicted_half_way_to_its_twin_is_taught_on_its_own_bar(seed):
    """Worlds 5 and 16 of the robustness study (k1 = 0): at the general goal the model predicts leg 4
    24-27 px from its true edges, beyond the default initial search (+-20 px), and its twin bar is
    ~50 px beyond them; WORLD_CHECKS' 40 px search reaches both bars and the pair tells them apart
    (par4_vision.init_search): leg 4 is taught on its own edges, within 0.3 px at both ends."""
    model = load_params()
    world = draw_world(load_params(), seed, WorldMagnitudes(k1=0.0))
    X = np.asarray(model.scenarios["general"], dtype=float)
    n_c, n_p, q, valid = taught_edges(world, model, X, tracker=VISION)
    assert valid.all()
    true = model_edges(world, igm(world.robot, X), X, CameraModel(world.camera))
    for i in range(4):
        for j in range(2):
            t = true.n_p[i, j] / np.linalg.norm(true.n_p[i, j, :2])
            ends = true.end_pixels[i] - ((true.end_pixels[i] @ t[:2]) + t[2])[:, None] * t[:2]  # on the true edge
            p = n_p[i, j] / np.linalg.norm(n_p[i, j, :2])
            assert np.abs(ends @ p[:2] + p[2]).max() < 0.3, (i, j)
    with pytest.raises(ValueError, match="leg 4 not found"):  # the default search does not reach leg 4
        taught_edges(world, model, X, tracker={**VISION, "init_search_range": 20.0})


def test_a_rough_short_leg_is_left_out_of_the_taught_goal():
    """World 8's random goal of the robustness study (k1 = 0): leg 2 is 39 px long there and the
    tracker's line of its edge 2 is 0.5 px off the world's, with a fit far rougher than the others'
    (the servo then settled 1.48 mm off: that edge's error depends on how the tracker came there).
    Under WORLD_CHECKS' goal_max_spread_ratio leg 2 is left out of s* (legs 1, 3, 4: N keeps rank 4);
    at the general goal of the same world nothing is. Measured with the sites on single rows
    (``row_blend`` and ``contrast_ramp`` off, the tracker of that study): the default tracker's
    interpolated sites fit that edge without the roughness, and the rule has nothing to act on."""
    from par4_bringup.pipeline import taught_edge_fits
    from par4_description.geometry import random_poses
    from par4_servo.goal import goal_from_edges

    model = load_params()
    world = draw_world(load_params(), 8, WorldMagnitudes(k1=0.0))
    ratio = WORLD_CHECKS["servo"]["goal_max_spread_ratio"]
    general = np.asarray(model.scenarios["general"], dtype=float)
    rng = np.random.default_rng(1000 + 8)  # benchmarks/robustness.py's first random goal of world 8
    random_goal = random_poses(model, 1, rng, min_axis_distance=10 * model.robot.leg_radius)[0]
    for X, left in ((random_goal, [1]), (general, [])):
        t = taught_edge_fits(world, model, X, tracker={**VISION, "row_blend": False, "contrast_ramp": 0.0})
        assert t.valid.all()
        g = goal_from_edges(model, t.n_c, t.n_p, t.valid, q=t.q, max_closure=0.1, residual=t.residual,
                            num_samples=t.num_samples, max_spread_ratio=ratio)
        assert np.flatnonzero(~g.edges.valid.all(axis=1)).tolist() == left
        assert g.L_camera is not None
