"""`par4 demo --world` teaches under the goal check the in-process studies use: the servo's
goal_max_closure_error is par4_bringup.teach_checks' allowance for the taught pose, when teaching
and in the run (no node started: the teaching and the run are replaced by recorders)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from par4_bringup import demo, world_teach
from par4_bringup.demo import GOAL_CLOSURE_PARAMETER, DemoConfig, run_demo
from par4_bringup.demo_nodes import WORLD_CHECKS
from par4_bringup.teach_checks import taught_closure_limit
from par4_description.params import load_params
from par4_servo.node_params import SCHEMA, servo_config

MODEL = load_params()


class _StartedError(Exception):
    """The run's nodes would start here."""


def _run(tmp_path: Path, monkeypatch, **options) -> tuple[dict, dict]:
    """run_demo up to the run's nodes -> (the teaching servo's parameters, run.json)."""
    taught: dict = {}

    def teach_in_world(model, nodes, env, logs, goal_file, noise, say, expected_pose, timeout=90.0):
        taught.update(nodes["servo"])
        world_teach.write_goal_file(goal_file, np.zeros((4, 2, 3)), np.zeros((4, 2, 3)), np.zeros(4))
        return world_teach.TaughtGoal(goal_file=goal_file, pose=np.asarray(expected_pose, dtype=float),
                                      q=np.zeros(4), captures=1)

    def run_nodes(*args, **kwargs):
        raise _StartedError

    monkeypatch.setattr(world_teach, "teach_in_world", teach_in_world)
    monkeypatch.setattr(demo, "_run_nodes", run_nodes)
    with pytest.raises(_StartedError):
        run_demo(DemoConfig(mode="lockstep", output=str(tmp_path / "runs"), quiet=True, report=False, **options))
    (run_json,) = (tmp_path / "runs").glob("*/run.json")
    return taught, json.loads(run_json.read_text())


@pytest.mark.parametrize("goal", [None, [0.08, 0.07, -0.8, 10.0]])
def test_the_world_demo_teaches_under_the_allowance_for_the_taught_pose(tmp_path, monkeypatch, goal):
    taught, info = _run(tmp_path, monkeypatch, world_seed=3, **({"goal": goal} if goal else {}))
    pose = np.asarray(MODEL.scenarios["general"], dtype=float) if goal is None else \
        np.array([*goal[:3], math.radians(goal[3])])
    limit = taught_closure_limit(MODEL, pose)
    assert taught[GOAL_CLOSURE_PARAMETER] == pytest.approx(limit.limit, rel=1e-12)
    assert info["nodes"]["servo"][GOAL_CLOSURE_PARAMETER] == pytest.approx(limit.limit, rel=1e-12)
    assert info["world"]["goal_check"] == limit.text()
    # not the world's fixed closure for the run's cycles: the allowance is the pose's
    assert abs(limit.limit - WORLD_CHECKS["servo"]["max_closure_error"]) > 5e-3
    assert taught["max_closure_error"] == WORLD_CHECKS["servo"]["max_closure_error"]


def test_the_pose_sets_the_allowance():
    a = taught_closure_limit(MODEL, np.asarray(MODEL.scenarios["general"], dtype=float)).limit
    b = taught_closure_limit(MODEL, np.array([0.08, 0.07, -0.8, math.radians(10.0)])).limit
    assert abs(a - b) > 1e-3, (a, b)


def test_an_explicit_servo_parameter_wins(tmp_path, monkeypatch):
    _, info = _run(tmp_path, monkeypatch, world_seed=3, extra={"servo": {GOAL_CLOSURE_PARAMETER: 0.05}})
    assert info["nodes"]["servo"][GOAL_CLOSURE_PARAMETER] == 0.05


def test_without_a_world_the_servo_keeps_its_goal_check(tmp_path, monkeypatch):
    taught, info = _run(tmp_path, monkeypatch)
    assert not taught and GOAL_CLOSURE_PARAMETER not in info["nodes"]["servo"]
    assert info["world"]["goal_check"] is None


def test_the_servo_checks_a_goal_within_goal_max_closure_error():
    values = {s.name: s.default for s in SCHEMA}
    assert servo_config(values, MODEL).goal_closure == values["max_closure_error"]  # 0: max_closure_error
    values[GOAL_CLOSURE_PARAMETER] = 0.0457
    assert servo_config(values, MODEL).goal_closure == 0.0457
    values[GOAL_CLOSURE_PARAMETER] = 1.5 * MODEL.hardware_limits.max_closure_error
    with pytest.raises(ValueError, match="hardware_limits.max_closure_error"):
        servo_config(values, MODEL)
