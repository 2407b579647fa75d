"""Issue 19's pairs where the vision failed the servo, through images (in-process lockstep pipeline).

The wrong-feature pair: the servo refused every frame from 2.2 s on (closure 30.3 mm > 30 mm: the
leg direction of leg 3 from its edges, 0.16 px off where the twin leg behind it touches its edge,
turned 2.2 deg) and stopped 12.9 mm from the goal. Two changes meet it: the edge locator's window
stops at the twin's border (the run then converges even without the check below), and each leg is
checked against the joints (par4_vision.consistency: a leg that would make the servo refuse is
dropped and re-initialised while it fails, the servo goes on with the others).
"""

from __future__ import annotations

import math

import numpy as np

from par4_bringup.pipeline import PipelineConfig, run_pipeline, teach_goal
from par4_description.params import load_params

MODEL = load_params()


def _pose(x, y, z, th_deg):
    return np.array([x, y, z, math.radians(th_deg)])


def test_a_leg_the_joints_disagree_with_is_dropped_and_the_goal_reached():
    start, goal = _pose(0.109, -0.091, -0.778, -4.562), _pose(-0.053, -0.104, -0.815, 16.924)
    run = run_pipeline(MODEL, start, teach_goal(MODEL, MODEL, goal), config=PipelineConfig(duration=8.0))
    pos, th = run.pose_error(goal)
    assert pos < 1e-4 and math.degrees(th) < 0.01, (pos, math.degrees(th), run.outcome, run.reasons)
    assert run.outcome == "converged", run.outcome
    assert not any("closure" in r for r in run.reasons), run.reasons  # the servo never had to refuse
