"""The in-process pipeline gives the nodes' results: the same cores in the same order, no ROS.

A lockstep demo run (four processes, real topics) and the pipeline from the same start, with the
same taught goal, are compared frame by frame on the ground truth. They agree exactly until the
nodes' run pairs some frame differently (the order in which two topics arrive is not fixed in DDS:
two demo runs differ from each other at that level too), and their final poses by less than the
spread of node runs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from par4_bag.decode import deserialize
from par4_bag.reader import open_bag
from par4_bringup.demo import DemoConfig, run_demo
from par4_bringup.pipeline import Pipeline, PipelineConfig, model_goal, run_pipeline, teach_goal
from par4_description import names
from par4_description.params import load_params

MODEL = load_params()
GENERAL = MODEL.scenarios["general"]


def ground_truth(bag: Path) -> np.ndarray:
    """(n, 4) poses of the bag's ground_truth/pose, one per frame stamp (repeated frames once)."""
    b = open_bag(bag)
    poses = {}
    for m in b.messages(["/" + names.GROUND_TRUTH_POSE]):
        p = deserialize(m.type_name, m.data)
        o = p.pose
        stamp = p.header.stamp.sec * 1_000_000_000 + p.header.stamp.nanosec
        poses[stamp] = [o.position.x, o.position.y, o.position.z, 2.0 * math.atan2(o.orientation.z, o.orientation.w)]
    return np.array([v for _, v in sorted(poses.items())])


@pytest.mark.ros
@pytest.mark.slow
def test_pipeline_follows_the_nodes(tmp_path):
    r = run_demo(DemoConfig(scenario="general", mode="lockstep", timeout=150.0, output=str(tmp_path), quiet=True,
                            report=False))
    X_nodes = ground_truth(Path(r.run_dir) / "bag")
    assert len(X_nodes) > 500, r
    run = run_pipeline(MODEL, MODEL.start_pose, teach_goal(MODEL, MODEL, GENERAL),
                       config=PipelineConfig(duration=(len(X_nodes) - 1) / 250.0, settle=math.inf))
    assert len(run.X) == len(X_nodes)
    # The same start; then the same to rounding until the nodes pair a frame differently (measured:
    # after 3 to 34 frames), and at most 0.02 mm apart on the way, as two node runs are.
    np.testing.assert_allclose(run.X[0], X_nodes[0], atol=1e-12)
    assert np.abs(run.X - X_nodes)[:, :3].max() < 2e-4
    # At the end both stand at the goal, within the spread of node runs of each other (measured:
    # 0.018 mm apart along the optical axis; node runs end 0.037-0.050 mm from the goal).
    np.testing.assert_allclose(run.X[-1, :3], X_nodes[-1, :3], atol=3e-5)
    assert abs(run.X[-1, 3] - X_nodes[-1, 3]) < math.radians(0.003)
    err_mm = 1e3 * run.pose_error(GENERAL)[0]
    assert err_mm < 0.1 and abs(err_mm - r.position_error_mm) < 0.03, (err_mm, r.position_error_mm)


def test_model_goal_and_taught_goal_agree_on_a_perfect_model():
    taught, computed = teach_goal(MODEL, MODEL, GENERAL), model_goal(MODEL, GENERAL)
    # The tracker's sub-pixel bias (0.01-0.04 px) is all that separates them.
    assert np.abs(taught.s_star("pixel") - computed.s_star("pixel")).max() < 1e-3


def test_pipeline_converges_to_a_taught_goal_and_reports_the_run():
    run = run_pipeline(MODEL, MODEL.start_pose, teach_goal(MODEL, MODEL, GENERAL), config=PipelineConfig(duration=6.0))
    pos, th = run.pose_error(GENERAL)
    assert pos < 1e-4 and math.degrees(th) < 0.01, (pos, th, run.outcome)
    assert run.error_norm[0] > 0.5 and run.error_norm[-1] < 1e-3
    assert run.valid.all() and run.used.all()
    assert run.t.shape == run.error_norm.shape == (len(run.X),)


def test_a_world_other_than_the_model_is_what_the_robot_and_camera_are():
    world = load_params(overrides={"camera.position": [0.005, 0.0, -2.5]})
    p = Pipeline(MODEL, MODEL.start_pose, model_goal(MODEL, GENERAL), world=world)
    assert p.sim.params is world and p.renderer.params is world
    assert p.predictor.params is MODEL and p.controller.params is MODEL
