"""`par4 demo --world`: the sim simulates a drawn world, the goal is taught in that world through the
servo's capture_goal, and the run converges to where the world robot was taught (ground truth)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from par4_bringup.demo import DemoConfig, run_demo
from par4_bringup.teach_checks import taught_closure_limit
from par4_description.params import default_params_path, load_params
from par4_description.world import WorldMagnitudes, draw_world, world_header, write_world

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_lockstep_demo_in_a_perturbed_world_reaches_the_goal_taught_in_it(tmp_path):
    """World 1 of the robustness study with k1 = 0 (the nominal model has no lens to undistort
    with): the model is nominal, the world differs by up to 5 mm / 0.5 deg per leg, 0.5 deg per
    encoder and 1 deg / 10 mm of camera pose. Joint-space control with that model misses the goal
    by 14 mm (benchmarks/robustness.py); servoing to a goal taught in the world reaches it within
    0.1 mm / 0.01 deg (docs/results.md: 0.0167 mm, 0.00073 deg). Not every drawn world does: see
    docs/results.md, "Robustness to calibration errors"."""
    model = load_params()
    world = draw_world(model, 1, WorldMagnitudes(k1=0.0))
    path = write_world(tmp_path / "world1.yaml", world, world_header(default_params_path(), 1, WorldMagnitudes(k1=0.0)))
    r = run_demo(DemoConfig(scenario="general", mode="lockstep", timeout=200.0, output=str(tmp_path / "runs"),
                            quiet=True, report=False, world_file=str(path)))
    assert r.outcome in ("converged", "settled"), r
    assert r.position_error_mm < 0.1 and r.theta_error_deg < 0.01, r
    info = json.loads((Path(r.run_dir) / "run.json").read_text())
    w = info["world"]
    assert w["teach"] == "pose" and w["world_given"] == str(path) and w["model_file"] == str(model.source)
    assert load_params(w["world_file"]).robot == world.robot  # the run folder holds the world simulated
    assert info["nodes"]["sim"]["world_file"] == w["world_file"]
    assert "world_file" not in info["nodes"]["servo"] and "world_file" not in info["nodes"]["vision"]
    goal = model.scenarios["general"]
    np.testing.assert_allclose(w["world_goal_pose"], [*goal[:3], math.degrees(goal[3])], atol=1e-9)
    # the goal the servo used is the one captured in the world (a goal file with the servo's q*)
    assert info["nodes"]["servo"]["goal_edges_file"].endswith("goal_edges.yaml")
    assert "teach_servo" in {p.name.split(".")[0] for p in (Path(r.run_dir) / "logs").iterdir()}
    # taught and run under the goal check of the in-process studies: the model's error at the goal
    limit = taught_closure_limit(model, np.asarray(goal, dtype=float))
    assert info["nodes"]["servo"]["goal_max_closure_error"] == pytest.approx(limit.limit, rel=1e-12)
    assert w["goal_check"] == limit.text()


def test_conflicting_world_options_are_refused(tmp_path):
    with pytest.raises(ValueError, match="not both"):
        run_demo(DemoConfig(world_file="w.yaml", world_seed=1, output=str(tmp_path), quiet=True))
    with pytest.raises(ValueError, match="teach"):
        run_demo(DemoConfig(teach="hand", output=str(tmp_path), quiet=True))
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: {colour: red}\n")
    with pytest.raises(ValueError, match="robot.colour"):
        run_demo(DemoConfig(world_file=str(bad), output=str(tmp_path), quiet=True))
