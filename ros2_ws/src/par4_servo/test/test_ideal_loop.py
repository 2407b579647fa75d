"""Closed loop with ideal features (no ROS): exponential decay, accuracy, leg decoupling, no FGM."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import par4_description
from par4_description import geometry, load_params
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.goal import goal_from_pose
from par4_servo.ideal_loop import decay, leg_coupling, pose_error, run_ideal_loop

PARAMS = load_params()
DT = 0.01  # 100 Hz


def _run(scenario: str, **cfg):
    goal_X = PARAMS.scenarios[scenario]
    c = Controller(PARAMS, ServoConfig(**cfg), goal_from_pose(PARAMS, goal_X))
    return run_ideal_loop(PARAMS, c, PARAMS.start_pose, DT, 40.0), goal_X


@pytest.mark.parametrize(("space", "scenario"), [("camera", "rotation"), ("camera", "general"),
                                                  ("pixel", "rotation")])
def test_seed_law_decays_exponentially_at_lambda(space, scenario):
    """The seed's law (N at the current features, constant gain) makes ||e|| decrease as
    exp(-lambda t): the rate over the first 90 % of the decay stays within 5 % of lambda
    (the discrete-time bias alone is -ln(1 - lambda dt) / dt / lambda - 1 = 0.5 % here)."""
    gain = 1.0
    r, goal_X = _run(scenario, feature_space=space, interaction="current", gain=gain, adaptive=False,
                     convergence_threshold=1e-6)
    assert r.outcome == "converged", r.outcome
    d = decay(r)
    assert d is not None and d.cycles > 100
    assert d.worst_relative_error(gain) < 0.05, d
    pe, te = pose_error(r.X_final, goal_X)
    assert pe < 1e-5 and te < math.radians(1e-3)


def test_pixel_space_seed_law_fails_the_general_scenario():
    """model.md's measurement, reproduced: pixel normals with N at the current features do not
    converge in the general scenario (a line near the pixel origin makes the error swing)."""
    r, goal_X = _run("general", feature_space="pixel", interaction="current", convergence_threshold=1e-6)
    assert r.outcome != "converged"


@pytest.mark.parametrize("scenario", ["rotation", "general"])
def test_default_configuration_reaches_the_goal(scenario):
    r, goal_X = _run(scenario, convergence_threshold=1e-6)
    assert r.outcome == "converged", r.outcome
    pe, te = pose_error(r.X_final, goal_X)
    assert pe < 1e-5 and te < math.radians(1e-3)  # 0.01 mm, 0.001 deg
    # Converged holds: the servo keeps answering CONVERGED with zero velocity.
    assert not r.qdot[-1].any()


@pytest.mark.parametrize(("space", "interaction"), [("camera", "current"), ("pixel", "current"),
                                                    ("camera", "mean")])
def test_pure_rotation_keeps_legs_3_4_edges_still(space, interaction):
    """Seed Fig. 7: legs 3, 4 sit on the C4 part; a rotation about z_e at C4 leaves their edges
    unchanged, so their errors start at 0 and stay below 1e-3 of those of legs 1, 2 (peak e^T e)."""
    r, _ = _run("rotation", feature_space=space, interaction=interaction, convergence_threshold=1e-6)
    assert r.outcome == "converged"
    assert r.error_sq[0, 4:].max() < 1e-20
    c = leg_coupling(r)
    assert c.error_ratio < 1e-3
    # What the law does with the joints of legs 3, 4 is measured (not the seed's "zero"): with N
    # at the current features they move (C4 drifts along the optical axis), see benchmarks/servo.py.
    assert c.qdot_ratio > 0.0


def test_controller_never_calls_the_fgm(monkeypatch):
    """x_e comes from the measurements (seed eqs. 19-22): with the FGM replaced by a function that
    raises, the controller still servos (the simulated robot keeps the original, as its truth)."""
    original = geometry.fgm

    def forbidden(*args, **kwargs):
        raise AssertionError("the controller called the FGM")

    monkeypatch.setattr(geometry, "fgm", forbidden)
    monkeypatch.setattr(par4_description, "fgm", forbidden)
    goal_X = PARAMS.scenarios["general"]
    c = Controller(PARAMS, ServoConfig(convergence_threshold=1e-5), goal_from_pose(PARAMS, goal_X))
    r = run_ideal_loop(PARAMS, c, PARAMS.start_pose, 0.02, 30.0, truth=original)
    assert r.outcome == "converged"
    assert pose_error(r.X_final, goal_X)[0] < 1e-4


def test_no_fgm_in_the_servo_sources():
    """Only the simulation (ideal_loop.py) may name the FGM."""
    pkg = Path(__file__).resolve().parents[1] / "par4_servo"
    offenders = [p.name for p in pkg.glob("*.py") if p.name != "ideal_loop.py" and "fgm(" in p.read_text()]
    assert offenders == []


def test_lost_leg_keeps_converging():
    """Edges of leg 2 marked invalid all along: they drop out of N (rank 4 kept), the servo converges."""
    goal_X = PARAMS.scenarios["general"]
    c = Controller(PARAMS, ServoConfig(convergence_threshold=1e-6), goal_from_pose(PARAMS, goal_X))
    original_step = c.step

    def step_without_leg_2(n_c, n_p, valid, q):
        valid = np.array(valid, copy=True)
        valid[1] = False
        return original_step(n_c, n_p, valid, q)

    c.step = step_without_leg_2
    r = run_ideal_loop(PARAMS, c, PARAMS.start_pose, 0.02, 40.0)
    assert r.outcome == "converged", r.outcome
    pe, te = pose_error(r.X_final, goal_X)
    assert pe < 1e-4 and te < math.radians(1e-2)
