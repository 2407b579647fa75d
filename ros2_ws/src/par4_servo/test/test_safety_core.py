"""Safety behaviours of the control core (no ROS): refused inputs, lost legs, singularities,
saturation, joint limits, convergence latch, goals."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.geometry import random_poses
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.features import EdgeInput
from par4_servo.goal import GoalError, goal_from_edges, goal_from_pose, joints_from_edges
from par4_servo.ideal_loop import run_ideal_loop
from par4_servo.safety import Watchdog, joint_limit_scale, ramp_scale, saturation_scale
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
ALL = np.ones((4, 2), dtype=bool)
X_GOAL = PARAMS.scenarios["general"]
GOAL = goal_from_pose(PARAMS, X_GOAL)
ME = model_edges(PARAMS, None, PARAMS.start_pose)
FREE = dict(max_joint_velocity=100.0)  # no saturation unless a test wants it


def _ctl(**cfg) -> Controller:
    return Controller(PARAMS, ServoConfig(**{**FREE, **cfg}), GOAL)


def _step(c: Controller, n_c=None, n_p=None, valid=None, q=None):
    return c.step(ME.n_c if n_c is None else n_c, ME.n_p if n_p is None else n_p,
                  ALL if valid is None else valid, ME.q if q is None else q)


def _holds(out, reason: Reason, state: ServoState = ServoState.HOLDING) -> None:
    assert out.state == state, out.reason
    assert reason in out.reasons, out.reason
    assert not out.qdot.any() and not out.twist.any()


def test_nominal_cycle_servos():
    out = _step(_ctl())
    assert out.state == ServoState.SERVOING and out.reasons == () and out.reason == ""
    assert np.isfinite(out.qdot).all() and np.abs(out.qdot).max() > 0.01
    assert out.used.all() and out.scale == 1.0


# --- refused inputs ------------------------------------------------------------------------------
def test_nan_anywhere_is_refused():
    c = _ctl()
    for where in ("n_c", "n_p"):
        bad = (ME.n_c if where == "n_c" else ME.n_p).copy()
        bad[2, 1, 0] = np.nan
        _holds(_step(c, **{where: bad}), Reason.NON_FINITE_INPUT)
    inf = ME.n_c.copy()
    inf[0, 0, 2] = np.inf
    valid = ALL.copy()
    valid[0, 0] = False  # even on an edge marked invalid
    _holds(_step(c, n_c=inf, valid=valid), Reason.NON_FINITE_INPUT)
    q = ME.q.copy()
    q[3] = np.nan
    _holds(_step(c, q=q), Reason.NON_FINITE_INPUT)


def test_wrong_shapes_are_refused():
    c = _ctl()
    _holds(_step(c, n_c=ME.n_c[:3]), Reason.MALFORMED_EDGES)
    _holds(_step(c, valid=np.ones(8, dtype=bool)), Reason.MALFORMED_EDGES)
    _holds(_step(c, q=ME.q[:3]), Reason.MALFORMED_JOINTS)


def test_non_unit_normal_is_refused_unless_invalid():
    c = _ctl()
    n = ME.n_c.copy()
    n[1, 0] *= 1.001
    _holds(_step(c, n_c=n), Reason.NON_UNIT_NORMAL)
    # The same edge marked invalid with zero normals (the LegEdge convention) is simply dropped.
    n[1, 0] = 0.0
    p = ME.n_p.copy()
    p[1, 0] = 0.0
    valid = ALL.copy()
    valid[1, 0] = False
    out = _step(c, n_c=n, n_p=p, valid=valid)
    assert out.state == ServoState.SERVOING and Reason.EDGES_DROPPED in out.reasons


def test_camera_and_pixel_normals_must_agree():
    p = ME.n_p.copy()
    p[1, 0] = ME.n_p[2, 0]  # a unit normal, but another edge's line
    _holds(_step(_ctl(), n_p=p), Reason.SPACES_DISAGREE)


def test_edges_inconsistent_with_the_joints_are_refused():
    c = _ctl()
    q = ME.q.copy()
    q[2] += math.radians(10.0)  # A_31 moves by l sin(10 deg) = 52 mm: u_3 cannot close the chain
    out = _step(c, q=q)
    _holds(out, Reason.INCONSISTENT_EDGES)
    assert "mm" in out.reason
    # Swapped edge labels of leg 1: u_1 from the edges flips sign (the nacelle cannot be measured).
    n_c, n_p = ME.n_c.copy(), ME.n_p.copy()
    n_c[0] = n_c[0, ::-1]
    n_p[0] = n_p[0, ::-1]
    _holds(_step(c, n_c=n_c, n_p=n_p), Reason.INCONSISTENT_EDGES)
    # The same on leg 3: its edges are not used, the servo goes on with the other six.
    n_c, n_p = ME.n_c.copy(), ME.n_p.copy()
    n_c[2] = n_c[2, ::-1]
    n_p[2] = n_p[2, ::-1]
    out = _step(c, n_c=n_c, n_p=n_p)
    assert out.state == ServoState.SERVOING and Reason.INCONSISTENT_EDGES in out.reasons, out.reason
    assert not out.used[2].any() and out.used[[0, 1, 3]].all() and "leg 3 not used" in out.reason
    # Edges of another pose (C4 6 cm higher) with the start joints.
    other = model_edges(PARAMS, None, PARAMS.start_pose + np.array([0.0, 0.0, 0.06, 0.0]))
    _holds(_step(c, n_c=other.n_c, n_p=other.n_p), Reason.INCONSISTENT_EDGES)


# --- lost legs ---------------------------------------------------------------------------------
def test_lost_leg_drops_out_of_N_and_servo_continues():
    c = _ctl()
    valid = ALL.copy()
    valid[2] = False  # leg 3
    out = _step(c, valid=valid)
    assert out.state == ServoState.SERVOING and Reason.EDGES_DROPPED in out.reasons
    assert not out.used[2].any() and out.used[[0, 1, 3]].all()
    assert not out.error[2].any() and out.edge_error_sq[4:6].tolist() == [0.0, 0.0]
    # One edge of leg 2 lost: its other edge still counts (u_2 implied by the measured nacelle).
    valid = ALL.copy()
    valid[1, 1] = False
    out = _step(c, valid=valid)
    assert out.state == ServoState.SERVOING and out.used[1].tolist() == [True, False]


def test_leg_1_or_4_lost_holds():
    c = _ctl()
    for leg in (0, 3):
        valid = ALL.copy()
        valid[leg, 1] = False
        _holds(_step(c, valid=valid), Reason.NACELLE_UNMEASURED)


def test_rank_deficient_N_holds():
    one = np.zeros((4, 2), dtype=bool)
    one[1, 0] = True  # a goal with a single edge: N has 3 rows
    goal = replace(GOAL, edges=EdgeInput(GOAL.edges.n_c, GOAL.edges.n_p, one))
    c = Controller(PARAMS, ServoConfig(interaction="current"), goal)
    _holds(_step(c), Reason.RANK_DEFICIENT)


# --- singularities, saturation, joint limits -------------------------------------------------
def test_singularity_slowdown_then_halt():
    ref = _step(_ctl())
    cond = ref.cond
    assert 20.0 < cond < 60.0
    out = _step(_ctl(cond_slowdown=20.0, cond_halt=60.0))
    assert out.state == ServoState.SERVOING and Reason.DECELERATE_FOR_SINGULARITY in out.reasons
    expected = (60.0 - cond) / (60.0 - 20.0)  # linear from 1 at cond_slowdown to 0 at cond_halt
    assert out.scale == pytest.approx(expected)
    np.testing.assert_allclose(out.qdot, expected * ref.qdot)
    _holds(_step(_ctl(cond_slowdown=10.0, cond_halt=20.0)), Reason.HALT_FOR_SINGULARITY)
    # Serial singularity of a leg: min |y_p.u| (about 0.96 here) against its thresholds.
    _holds(_step(_ctl(yu_slowdown=0.999, yu_halt=0.99)), Reason.HALT_FOR_SINGULARITY)
    out = _step(_ctl(yu_slowdown=0.999, yu_halt=0.5))
    assert Reason.DECELERATE_FOR_SINGULARITY in out.reasons and 0.0 < out.scale < 1.0


def test_saturation_keeps_the_direction():
    ref = _step(_ctl())
    out = _step(_ctl(max_joint_velocity=0.01))
    assert Reason.VELOCITY_SATURATED in out.reasons and out.state == ServoState.SERVOING
    assert np.abs(out.qdot).max() == pytest.approx(0.01)
    k = 0.01 / np.abs(ref.qdot).max()
    np.testing.assert_allclose(out.qdot, k * ref.qdot)
    np.testing.assert_allclose(out.twist, k * ref.twist)


def test_joint_limit_scales_then_halts():
    ref = _step(_ctl())
    i = int(np.argmax(ref.qdot))  # a joint moving up
    assert ref.qdot[i] > 0
    horizon = 0.05
    room = 0.2 * ref.qdot[i] * horizon  # it would cover 5 times the room within the horizon
    lo = math.radians(-20.0)
    out = _step(_ctl(joint_limits=(lo, ME.q[i] + room), joint_limit_horizon=horizon))
    assert Reason.DECELERATE_FOR_JOINT_BOUND in out.reasons
    assert out.qdot[i] * horizon == pytest.approx(room)
    np.testing.assert_allclose(out.qdot, 0.2 * ref.qdot)
    _holds(_step(_ctl(joint_limits=(lo, float(ME.q[i])))), Reason.HALT_FOR_JOINT_BOUND)


def test_joint_limit_never_passed_in_closed_loop():
    """A limit on the way to the goal: the joints approach it and stop, never beyond (dt <= horizon)."""
    free = run_ideal_loop(PARAMS, _ctl(), PARAMS.start_pose, 0.02, 30.0)
    peak = free.q.max(axis=0)
    i = int(np.argmax(peak - free.q[0]))  # the joint that rises most
    limit = float(free.q[0, i] + 0.5 * (peak[i] - free.q[0, i]))
    c = _ctl(joint_limits=(math.radians(-20.0), limit), joint_limit_horizon=0.05)
    r = run_ideal_loop(PARAMS, c, PARAMS.start_pose, 0.02, 30.0, stall_window=2.0)
    assert r.outcome != "converged"
    assert r.q[:, i].max() <= limit and r.q_final[i] <= limit
    assert limit - r.q[:, i].max() < 1e-3  # it did get close


def test_ramp_and_scales_worked_values():
    assert ramp_scale(50.0, 100.0, 200.0) == 1.0
    assert ramp_scale(150.0, 100.0, 200.0) == 0.5
    assert ramp_scale(250.0, 100.0, 200.0) == 0.0
    assert ramp_scale(0.06, 0.1, 0.02) == pytest.approx(0.5)  # smaller is worse
    assert ramp_scale(float("nan"), 1.0, 2.0) == 0.0
    assert saturation_scale(np.array([0.5, -2.0, 1.0, 0.0]), 1.0) == 0.5
    lim = np.array([-1.0, 1.0])
    # joint 0 at 0.9 moving up at 4 rad/s: room 0.1 rad over 0.05 s allows 2 rad/s -> scale 0.5.
    assert joint_limit_scale(np.array([0.9, 0, 0, 0]), np.array([4.0, 0, 0, 0]), lim, 0.05) == pytest.approx(0.5)
    # Outside the range, moving back in is allowed; further out is not.
    assert joint_limit_scale(np.array([1.2, 0, 0, 0]), np.array([-1.0, 0, 0, 0]), lim, 0.05) == 1.0
    assert joint_limit_scale(np.array([1.2, 0, 0, 0]), np.array([1.0, 0, 0, 0]), lim, 0.05) == 0.0


def test_watchdog_staleness():
    w = Watchdog(0.05, margin=0.005)
    assert not w.edges_stale(10**12) and not w.joints_stale(10**12)  # nothing received yet
    w.edges_received(0)
    w.joints_received(0)
    assert not w.edges_stale(44_000_000)
    assert w.edges_stale(46_000_000) and w.joints_stale(46_000_000)  # > timeout - margin
    with pytest.raises(ValueError):
        Watchdog(0.05, margin=0.05)


def test_watchdog_counts_from_the_newest_edges_stamp_when_given_the_clock():
    """Edges that arrive late (their stamp 30 ms before their arrival) are stale 45 ms after their
    stamp, not after their arrival; without the clock only the arrival counts."""
    w = Watchdog(0.05, margin=0.005)
    w.edges_received(30_000_000, stamp_ns=0)  # received at 30 ms, stamped 0 (same time base here)
    assert not w.edges_stale(40_000_000, clock_ns=40_000_000)
    assert w.edges_stale(46_000_000, clock_ns=46_000_000)  # 46 ms after the stamp
    assert not w.edges_stale(46_000_000)  # 16 ms after the arrival
    w.edges_received(31_000_000, stamp_ns=-10_000_000)  # an older stamp does not move it back
    assert w.newest_edges_stamp_ns == 0


# --- convergence and goals ----------------------------------------------------------------------
def test_converged_latches_and_resumes():
    c = Controller(PARAMS, ServoConfig(convergence_threshold=1e-5), GOAL)
    g = model_edges(PARAMS, None, X_GOAL)
    out = c.step(g.n_c, g.n_p, ALL, g.q)
    assert out.state == ServoState.CONVERGED and not out.qdot.any() and out.error_norm < 1e-12
    # A small disturbance (||e_c|| between the threshold and resume_factor times it) keeps holding.
    # ||e_c|| is linear in a small displacement: scale a probe displacement to 1.5 times the threshold.
    dx = np.array([1e-7, 0.0, 0.0, 0.0])
    probe = model_edges(PARAMS, None, X_GOAL + dx)
    e_probe = Controller(PARAMS, ServoConfig(), GOAL).step(probe.n_c, probe.n_p, ALL, probe.q).error_norm_camera
    m1 = model_edges(PARAMS, None, X_GOAL + dx * (1.5e-5 / e_probe))
    out1 = c.step(m1.n_c, m1.n_p, ALL, m1.q)
    assert 1e-5 < out1.error_norm_camera < 2e-5 and out1.state == ServoState.CONVERGED
    m2 = model_edges(PARAMS, None, X_GOAL + np.array([1e-3, 0.0, 0.0, 0.0]))
    assert c.step(m2.n_c, m2.n_p, ALL, m2.q).state == ServoState.SERVOING


def test_no_goal_is_idle_and_invalid_goal_faults():
    c = Controller(PARAMS, ServoConfig())
    _holds(_step(c), Reason.NO_GOAL, ServoState.IDLE)
    with pytest.raises(GoalError):
        goal_from_pose(PARAMS, [0.0, 0.0, -5.0, 0.0])  # unreachable
    with pytest.raises(GoalError):
        goal_from_pose(PARAMS, [0.0, 0.0, float("nan"), 0.0])
    c.reject_goal("goal pose unreachable")
    out = _step(c)
    _holds(out, Reason.INVALID_GOAL, ServoState.FAULT)
    assert "unreachable" in out.reason
    c.set_goal(GOAL)
    assert _step(c).state == ServoState.SERVOING


def test_goal_from_edges_estimates_the_joints():
    rng = np.random.default_rng(5)
    for X in random_poses(PARAMS, 20, rng):
        me = model_edges(PARAMS, None, X)
        q = joints_from_edges(PARAMS, EdgeInput(me.n_c, me.n_p, ALL))
        np.testing.assert_allclose(q, me.q, atol=1e-9)
    g_edges = goal_from_edges(PARAMS, GOAL.edges.n_c, GOAL.edges.n_p, ALL)
    assert g_edges.q_estimated
    np.testing.assert_allclose(g_edges.L_camera, GOAL.L_camera, atol=1e-9)
    # Same commands from the pose goal and the recorded-edges goal.
    a, b = _step(Controller(PARAMS, ServoConfig(), GOAL)), _step(Controller(PARAMS, ServoConfig(), g_edges))
    np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-9)


def test_goal_edges_are_checked():
    bad = GOAL.edges.n_c.copy()
    bad[0, 0] *= 2.0
    with pytest.raises(GoalError, match="NON_UNIT_NORMAL"):
        goal_from_edges(PARAMS, bad, GOAL.edges.n_p, ALL)
    one = np.zeros((4, 2), dtype=bool)
    one[0, 0] = True
    with pytest.raises(GoalError, match="valid edges"):
        goal_from_edges(PARAMS, GOAL.edges.n_c, GOAL.edges.n_p, one)
    # Joints that do not close the chains with the goal edges.
    with pytest.raises(GoalError, match="inconsistent"):
        goal_from_edges(PARAMS, GOAL.edges.n_c, GOAL.edges.n_p, ALL, q=GOAL.q + np.radians([0, 0, 10.0, 0]))
    # Without legs 1 and 4 the desired interaction is unknown: 'mean' faults, 'current' servos.
    part = ALL.copy()
    part[0] = False
    g = goal_from_edges(PARAMS, GOAL.edges.n_c, GOAL.edges.n_p, part)
    assert g.q is None and g.L_camera is None
    _holds(_step(Controller(PARAMS, ServoConfig(interaction="mean"), g)), Reason.INVALID_GOAL, ServoState.FAULT)
    assert _step(Controller(PARAMS, ServoConfig(interaction="current"), g)).state == ServoState.SERVOING
