"""Frames, leg ends, IGM and FGM (model.md "Frames and nominal geometry")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from par4_description import geometry as g


def workspace_corners(params) -> np.ndarray:
    ws = params.workspace
    return np.array(list(itertools.product(*zip(ws.lower, ws.upper, strict=True))))


def test_start_pose_joints_and_frames(params):
    r = params.robot
    q = g.igm(r, params.start_pose)
    # model.md: q ~ 40 deg at the start pose; legs 1, 2 and 3, 4 are symmetric pairs.
    assert np.all((np.degrees(q) > 30) & (np.degrees(q) < 50))
    assert math.isclose(q[0], q[1], abs_tol=1e-12) and math.isclose(q[2], q[3], abs_tol=1e-12)
    x_p, y_p, z_p = g.arm_frames(r, q)
    for a, b in itertools.combinations((x_p, y_p, z_p), 2):
        assert np.allclose((a * b).sum(axis=1), 0.0)
    assert np.allclose(np.cross(z_p, x_p), y_p)
    assert np.allclose(np.linalg.norm(x_p, axis=1), 1.0)
    # y_p = d x_p / d q (seed eq. 10)
    h = 1e-6
    dx = (g.arm_frames(r, q + h)[0] - g.arm_frames(r, q - h)[0]) / (2 * h)
    assert np.allclose(dx, y_p, atol=1e-9)
    # arms point down and outwards: A_i below the motor plane, further from the axis than P_i
    A = g.arm_ends(r, q)
    assert np.all(A[:, 2] < 0) and np.all(np.hypot(A[:, 0], A[:, 1]) > r.motor_radius)


def test_leg_ends_close_the_chains(params, poses):
    r = params.robot
    for X in poses:
        q = g.igm(r, X)
        A, B = g.leg_ends(r, q, X)
        assert A.shape == B.shape == (4, 2, 3)
        assert np.allclose(np.linalg.norm(B - A, axis=2), r.forearm_length, atol=1e-12)
        # both legs of a forearm are parallel (parallelogram): A_i1 B_i1 = A_i2 B_i2
        assert np.allclose(B[:, 0] - A[:, 0], B[:, 1] - A[:, 1], atol=1e-12)
        assert np.allclose(A[:, 1] - A[:, 0], r.parallelogram_width * g.motor_axes(r))
        # B_i = C4 + eps_i h y_e + b_i; C1 = C4 + h y_e
        _, y_e, _ = g.nacelle_frame(X)
        Bi = g.ball_joint_centres(r, X)
        assert np.allclose(Bi[0], X[:3] + r.nacelle_rod * y_e + r.b[0])
        assert np.allclose(Bi[3], X[:3] + r.b[3])
        assert np.allclose(0.5 * (B[:, 0] + B[:, 1]), Bi)
        assert np.allclose(np.abs(g.fgm_residual(r, q, X)), 0.0, atol=1e-12)


def test_nacelle_frame():
    x_e, y_e, z_e = g.nacelle_frame(np.array([0.0, 0.0, -0.9, math.radians(30)]))
    assert np.allclose(np.cross(y_e, z_e), x_e) and np.allclose(z_e, [0, 0, 1])
    assert np.allclose(y_e, [-0.5, math.sqrt(3) / 2, 0.0])


def test_igm_then_fgm_returns_the_pose(params, poses):
    r = params.robot
    for X in poses:
        q = g.igm(r, X)
        guess = params.start_pose
        Xf = g.fgm(r, q, guess)
        assert np.max(np.abs(Xf - X)) < 1e-9


def test_fgm_from_far_guesses_never_returns_a_wrong_pose(params, poses):
    """Newton from far guesses either finds the pose or raises: other assembly modes exist
    (the same q and IGM branch admit a nacelle with |theta| near 180 deg), they are refused."""
    r = params.robot
    rng = np.random.default_rng(7)
    outcomes = {"found": 0, "raised": 0}
    for X in poses:
        q = g.igm(r, X)
        for _ in range(4):
            guess = X + rng.normal(0.0, [0.4, 0.4, 0.4, 1.5])
            try:
                Xf = g.fgm(r, q, guess)
            except g.FGMNotConvergedError as exc:
                assert exc.iterations >= 0 and "FGM did not converge" in str(exc)
                outcomes["raised"] += 1
                continue
            assert np.max(np.abs(Xf - X)) < 1e-9, (X, guess, Xf)
            outcomes["found"] += 1
    assert outcomes["found"] > 0 and outcomes["raised"] > 0, outcomes


def test_fgm_other_assembly_mode_is_refused(params):
    r = params.robot
    X = np.array([0.05, 0.02, -0.85, 0.3])
    q = g.igm(r, X)
    # Solve without the mode check from the mirrored nacelle angle: another exact solution exists.
    other = g.fgm(r, q, X + [0.0, 0.08, 0.04, math.pi - 0.6], check_branch=False)
    assert np.max(np.abs(g.fgm_residual(r, q, other))) < 1e-12
    assert abs(other[3]) > math.pi / 2 and np.allclose(g.igm(r, other), q)
    with pytest.raises(g.FGMNotConvergedError, match="assembly mode"):
        g.fgm(r, q, X + [0.0, 0.08, 0.04, math.pi - 0.6])


def test_fgm_reports_iterations_and_residual(params):
    r = params.robot
    q = g.igm(r, params.start_pose)
    with pytest.raises(g.FGMNotConvergedError) as info:
        g.fgm(r, q, params.start_pose + [0.05, 0.0, 0.0, 0.1], max_iter=1)
    assert info.value.iterations == 1 and info.value.residual > 0
    assert "too many iterations" in str(info.value)
    with pytest.raises(g.FGMNotConvergedError):
        g.fgm(r, np.radians([170.0, 0.0, 0.0, 0.0]), params.start_pose)


@pytest.mark.parametrize(
    ("X", "words"),
    [
        ([0.0, 0.0, -2.0, 0.0], "too far"),
        ([0.0, 0.0, -0.2, 0.0], "too close"),
        ([0.9, 0.0, -0.9, 0.0], "leg "),
    ],
)
def test_unreachable_pose(params, X, words):
    with pytest.raises(g.UnreachablePoseError, match=words) as info:
        g.igm(params.robot, np.array(X))
    assert 1 <= info.value.leg <= 4 and str(info.value).startswith(f"leg {info.value.leg}:")
    assert isinstance(info.value, ValueError)


def test_workspace_within_joint_limits(params):
    """Every pose of the workspace box (corners and samples) is reachable within the joint limits."""
    r = params.robot
    lo, hi = params.joint_limits
    rng = np.random.default_rng(3)
    for X in np.vstack([workspace_corners(params), g.random_poses(params, 500, rng)]):
        q = g.igm(r, X)
        assert np.all((q > lo) & (q < hi)), (X, np.degrees(q))
    for X in [params.start_pose, *params.scenarios.values()]:
        assert g.in_workspace(params, X)


def test_in_workspace_and_random_poses(params):
    rng = np.random.default_rng(0)
    P = g.random_poses(params, 200, rng)
    assert P.shape == (200, 4)
    assert all(g.in_workspace(params, X) for X in P)
    assert not g.in_workspace(params, np.array([0.2, 0.0, -0.9, 0.0]))
    assert not g.in_workspace(params, np.array([0.0, 0.0, -0.9, math.radians(31)]))
    assert np.all(P.min(axis=0) < params.workspace.lower + 0.2 * (params.workspace.upper - params.workspace.lower))


def test_wrong_shapes_raise(params):
    r = params.robot
    with pytest.raises(ValueError, match="shape"):
        g.igm(r, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        g.arm_frames(r, np.zeros((4, 1)))
    with pytest.raises(ValueError, match="shape"):
        g.leg_ends(r, np.zeros(4), np.zeros(5))
    with pytest.raises(ValueError):
        g.igm(r, np.array([0.0, 0.0, np.nan, 0.0]))


def _reference_fgm(r, q, X0, tol=1e-12, max_iter=50):
    """Plain numpy Newton on fgm_residual with the analytic Jacobian (no branch check)."""
    X = np.asarray(X0, dtype=float).copy()
    for _ in range(max_iter):
        f = g.fgm_residual(r, q, X)
        if np.max(np.abs(f)) < tol:
            break
        d = g.ball_joint_centres(r, X) - g.arm_ends(r, q)
        x_e = np.array([np.cos(X[3]), np.sin(X[3]), 0.0])
        J = np.hstack((d, -(r.eps_h * (d @ x_e))[:, None])) / r.forearm_length
        X -= np.linalg.solve(J, f)
    X[3] = g.wrap_angle(X[3])
    return X


def test_fgm_matches_a_plain_newton_iteration(params, poses):
    """The scalar-arithmetic FGM gives the poses of a straightforward numpy Newton (to 1e-9), warm or cold."""
    r = params.robot
    rng = np.random.default_rng(7)
    for X in poses[:20]:
        q = g.igm(r, X)
        for guess in (X + rng.normal(0.0, [0.003, 0.003, 0.003, 0.01]), params.start_pose):
            assert np.allclose(g.fgm(r, q, guess), _reference_fgm(r, q, guess), atol=1e-9, rtol=0.0)


def test_fgm_singular_jacobian_is_refused():
    """The Newton step refuses a (numerically) singular Jacobian and solves a regular one."""
    step, cond = g._newton_step(np.zeros((4, 4)), [1.0, 0.0, 0.0, 0.0])
    assert step is None and not cond < 1e12
    J = np.eye(4)
    J[3] = J[2] * (1.0 + 1e-15)
    step, cond = g._newton_step(J, [1.0, 0.0, 0.0, 0.0])
    assert step is None and cond > 1e12
    step, _ = g._newton_step(np.diag([1.0, 2.0, 4.0, 8.0]), [1.0, 1.0, 1.0, 1.0])
    assert np.allclose(step, [1.0, 0.5, 0.25, 0.125])
