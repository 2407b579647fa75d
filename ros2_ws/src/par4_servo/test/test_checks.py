"""Safety checks against the robot (par4_servo.checks): edges against the joints, goals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.geometry import random_poses
from par4_description.lines import leg_axes
from par4_servo.checks import axis_points_camera, edges_off_side, goal_pose_problem
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.goal import goal_from_pose
from par4_servo.ideal_loop import run_ideal_loop
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
R = PARAMS.robot.leg_radius
ALL = np.ones((4, 2), dtype=bool)
GOAL = goal_from_pose(PARAMS, PARAMS.scenarios["general"])
ME = model_edges(PARAMS, None, PARAMS.start_pose)


def test_axis_points_are_the_models_leg_axis_points():
    A_c = leg_axes(PARAMS, ME.q, PARAMS.start_pose)[0]  # A_i1 in F_c
    assert np.allclose(axis_points_camera(PARAMS, ME.q), A_c, atol=1e-12)


def test_model_edges_satisfy_A_dot_n_equals_minus_R_over_the_workspace():
    for X in random_poses(PARAMS, 50, np.random.default_rng(1)):
        me = model_edges(PARAMS, None, X)
        A_c = axis_points_camera(PARAMS, me.q)
        assert np.allclose((me.n_c * A_c[:, None, :]).sum(-1), -R, atol=1e-9)
        assert not edges_off_side(A_c, me.n_c, ALL, R).any()


def test_flipped_normals_are_off_side():
    A_c = axis_points_camera(PARAMS, ME.q)
    assert edges_off_side(A_c, -ME.n_c, ALL, R).all()  # all flipped: A . n = +R
    one = ME.n_c.copy()
    one[2, 0] *= -1.0  # one edge of leg 3 flipped: the mean of the pair is 0
    bad = edges_off_side(A_c, one, ALL, R)
    assert bad[2].all() and bad.sum() == 2
    lone = ALL.copy()
    lone[2, 1] = False  # its twin lost: the flipped edge alone is refused, by its own distance
    bad = edges_off_side(A_c, one, lone, R)
    assert bad[2, 0] and bad.sum() == 1
    assert not edges_off_side(A_c, -ME.n_c, np.zeros((4, 2), dtype=bool), R).any()  # invalid: not looked at


def test_pair_mean_tolerates_large_errors_on_A():
    """An error of 0.3 m on every A_i1 (in any direction) moves the pair mean by (R / n) 0.3 m < R / 2;
    a lone edge is refused by it (its tolerance is R)."""
    A_c = axis_points_camera(PARAMS, ME.q)
    rng = np.random.default_rng(2)
    for _ in range(20):
        dA = rng.normal(size=(4, 3))
        dA *= 0.3 / np.linalg.norm(dA, axis=1, keepdims=True)
        assert not edges_off_side(A_c + dA, ME.n_c, ALL, R).any()


def test_sign_flipped_normals_give_zero_commands_and_a_reason():
    c = Controller(PARAMS, ServoConfig(), GOAL)
    out = c.step(-ME.n_c, -ME.n_p, ALL, ME.q)
    assert out.state == ServoState.HOLDING
    assert Reason.EDGES_OFF_SIDE in out.reasons and Reason.NACELLE_UNMEASURED in out.reasons, out.reason
    assert not out.qdot.any() and not out.twist.any()
    assert "leg 1 edge 1" in out.reason


def test_one_flipped_leg_is_dropped_and_the_rest_servo():
    n_c, n_p = ME.n_c.copy(), ME.n_p.copy()
    n_c[2], n_p[2] = -n_c[2], -n_p[2]  # leg 3 both flipped
    out = Controller(PARAMS, ServoConfig(), GOAL).step(n_c, n_p, ALL, ME.q)
    assert out.state == ServoState.SERVOING, out.reason
    assert Reason.EDGES_OFF_SIDE in out.reasons and not out.used[2].any() and out.used[[0, 1, 3]].all()


class _Flipped:
    """A controller fed the negated normals (all 8 edges, both spaces)."""

    def __init__(self, ctl: Controller) -> None:
        self.ctl = ctl

    def step(self, n_c, n_p, valid, q):
        return self.ctl.step(-np.asarray(n_c), -np.asarray(n_p), valid, q)


def test_ideal_loop_with_flipped_normals_never_moves():
    """The loop that went 150 -> 255 mm from the goal at saturated speed without the check."""
    res = run_ideal_loop(PARAMS, _Flipped(Controller(PARAMS, ServoConfig(), GOAL)), PARAMS.start_pose, 0.004, 1.0,
                         stop_on_converged=False)
    assert res.outcome.startswith("held:") and "wrong side" in res.outcome, res.outcome
    assert not res.qdot.any()


def test_nominal_ideal_loop_unchanged():
    X_goal = PARAMS.scenarios["general"]
    res = run_ideal_loop(PARAMS, Controller(PARAMS, ServoConfig(convergence_threshold=1e-6), GOAL),
                         PARAMS.start_pose, 0.004, 40.0)
    assert res.outcome == "converged", res.outcome
    assert np.linalg.norm(res.X_final[:3] - X_goal[:3]) < 1e-5


@pytest.mark.parametrize("goal, words", [
    ((0.0, 0.0, -0.9, 80.0), "theta = 80 not in [-30, 30] deg"),
    ((0.5, 0.0, -0.9, 0.0), "x = 0.5 not in"),
    ((0.0, 0.0, -0.9, 100.0), "outside the workspace"),
])
def test_goal_outside_the_workspace_is_refused(goal, words):
    X = np.array([goal[0], goal[1], goal[2], math.radians(goal[3])])
    why = goal_pose_problem(PARAMS, X)
    assert why is not None and words in why, why


def test_goals_in_the_workspace_pass():
    assert goal_pose_problem(PARAMS, PARAMS.scenarios["general"]) is None
    for X in random_poses(PARAMS, 20, np.random.default_rng(3)):
        assert goal_pose_problem(PARAMS, X) is None


def test_flipped_goal_edges_with_their_joints_are_refused():
    from par4_servo.goal import GoalError, goal_from_edges

    me = model_edges(PARAMS, None, PARAMS.scenarios["general"])
    with pytest.raises(GoalError, match="wrong side"):
        goal_from_edges(PARAMS, -me.n_c, -me.n_p, ALL, q=me.q)
    assert goal_from_edges(PARAMS, me.n_c, me.n_p, ALL, q=me.q).q is not None
