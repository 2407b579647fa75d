"""`par4 demo --world`'s vision settings (WORLD_CHECKS) against a world unlike the model: a leg the
model predicts far off stays tracked, where the tracker's defaults (for a calibrated model) lose it."""

from __future__ import annotations

import numpy as np
import pytest

from par4_bringup.demo_nodes import WORLD_CHECKS
from par4_bringup.pipeline import PipelineConfig, run_pipeline, teach_goal
from par4_description.params import load_params
from par4_description.world import WorldMagnitudes, draw_world

VISION = {k.removeprefix("tracker."): v for k, v in WORLD_CHECKS["vision"].items()}


@pytest.mark.slow
def test_a_leg_predicted_far_off_stays_tracked():
    """World 2 of the robustness study (k1 = 0): the model predicts leg 1 about 27 px from its true
    edges. With the tracker's max_prediction_gap (15 px) it is re-initialised at every frame, which
    searches +-20 px, until it misses at frame 93 and the servo holds (x_e needs leg 1); with
    WORLD_CHECKS' 40 px it is tracked (docs/results.md, "Robustness to calibration errors")."""
    model = load_params()
    world = draw_world(load_params(), 2, WorldMagnitudes(k1=0.0))
    goal = teach_goal(world, model, model.scenarios["general"], tracker=VISION)
    runs = {}
    for name, tracker in (("world", VISION), ("defaults", {**VISION, "max_prediction_gap": 15.0})):
        cfg = PipelineConfig(duration=110 / 250.0, servo={"max_closure_error": 0.1}, tracker=tracker)
        runs[name] = run_pipeline(model, model.start_pose, goal, world=world, config=cfg)
    assert len(runs["world"].t) >= 100
    assert runs["world"].valid[:, :2].all()  # leg 1's two edges in every frame
    assert not runs["defaults"].valid[:, :2].all()  # the setting is what keeps it
    assert np.all(runs["world"].error_norm[-10:] < runs["world"].error_norm[0])
