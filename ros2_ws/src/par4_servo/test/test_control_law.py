"""The control law (seed eqs. 43-48) against independent finite differences of the model's edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.geometry import igm
from par4_description.interaction import edge_error, error_matrix_N
from par4_description.params import ParamError
from par4_interfaces.msg import ServoStatus
from par4_servo.config import ServoConfig, adaptive_gain
from par4_servo.control import Controller, solve_twist
from par4_servo.features import interaction_matrices, leg_geometry
from par4_servo.goal import goal_from_pose
from par4_servo.status import REASON_TEXT, Reason, ServoState

PARAMS = load_params()
ALL = np.ones((4, 2), dtype=bool)
X_CUR = np.array([0.03, -0.02, -0.88, math.radians(7.0)])
X_GOAL = PARAMS.scenarios["general"]


def _s(X: np.ndarray, space: str) -> np.ndarray:
    me = model_edges(PARAMS, None, X)
    return me.n_c if space == "camera" else me.n_p


@pytest.mark.parametrize("space", ["camera", "pixel"])
def test_edot_equals_N_V_by_finite_differences(space):
    """de/dt along a twist V, from central differences of the model's edges, equals N V (eqs. 44-46).

    N is built the way the controller builds it: leg geometry from the measured edges and joints
    (u_i from the edges, x_e from eqs. 19-22), cL (eq. 42), pL (eq. 31), N = -[s*]x L.
    """
    me = model_edges(PARAMS, None, X_CUR)
    s_star = _s(X_GOAL, space)
    geom, reason, _ = leg_geometry(PARAMS, me.q, me.n_c, ALL)
    assert reason == Reason.NONE
    N = error_matrix_N(s_star, interaction_matrices(PARAMS, geom, me.n_c, ALL, space)).reshape(24, 4)
    rng = np.random.default_rng(3)
    for _ in range(3):
        V = rng.normal(size=4) * np.array([0.05, 0.05, 0.05, 0.3])
        h = 1e-6
        e_plus = edge_error(_s(X_CUR + h * V, space), s_star).reshape(24)
        e_minus = edge_error(_s(X_CUR - h * V, space), s_star).reshape(24)
        fd = (e_plus - e_minus) / (2 * h)
        assert np.linalg.norm(N @ V - fd) < 1e-6 * np.linalg.norm(fd)


def test_qdot_is_D_inv_V_by_finite_differences():
    """The commanded qdot moves the joints as the IGM does along the commanded twist (eqs. 13-15, 48)."""
    c = Controller(PARAMS, ServoConfig(interaction="current", max_joint_velocity=100.0),
                   goal_from_pose(PARAMS, X_GOAL))
    me = model_edges(PARAMS, None, X_CUR)
    out = c.step(me.n_c, me.n_p, ALL, me.q)
    assert out.state == ServoState.SERVOING
    h = 1e-6
    fd = (igm(PARAMS.robot, X_CUR + h * out.twist) - igm(PARAMS.robot, X_CUR - h * out.twist)) / (2 * h)
    np.testing.assert_allclose(out.qdot, fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("space", ["camera", "pixel"])
@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_twist_is_minus_lambda_pinv_N_e(space, interaction):
    """V = -lambda N+ e with N at the current / desired / mean features (eq. 47), N+ by numpy's SVD."""
    gain = 0.7
    goal = goal_from_pose(PARAMS, X_GOAL)
    c = Controller(PARAMS, ServoConfig(feature_space=space, interaction=interaction, gain=gain, adaptive=False,
                                       max_joint_velocity=100.0, cond_slowdown=1e8, cond_halt=1e9), goal)
    me = model_edges(PARAMS, None, X_CUR)
    out = c.step(me.n_c, me.n_p, ALL, me.q)
    assert out.state == ServoState.SERVOING, out.reason
    s, s_star = (me.n_c, goal.edges.n_c) if space == "camera" else (me.n_p, goal.edges.n_p)
    geom, _, _ = leg_geometry(PARAMS, me.q, me.n_c, ALL)
    L_cur = interaction_matrices(PARAMS, geom, me.n_c, ALL, space)
    L_des = goal.L_star(space)
    L = {"current": L_cur, "desired": L_des, "mean": 0.5 * (L_cur + L_des)}[interaction]
    N = error_matrix_N(s_star, L).reshape(24, 4)
    e = edge_error(s, s_star).reshape(24)
    np.testing.assert_allclose(out.twist, -gain * np.linalg.pinv(N) @ e, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out.error.reshape(24), e, atol=1e-15)
    assert out.cond == pytest.approx(np.linalg.cond(N), rel=1e-6)
    assert out.error_norm == pytest.approx(np.linalg.norm(e))


def test_solve_twist_rank_deficient():
    N = np.zeros((6, 4))
    N[:, :3] = np.random.default_rng(0).normal(size=(6, 3))
    V, cond = solve_twist(N, np.ones(6), 1.0)
    assert cond == math.inf and not V.any()


def test_adaptive_gain_is_vispa_formula():
    # lambda(0) = l0, lambda(inf) = linf, slope at 0 = -l0'.
    assert adaptive_gain(0.0, 4.0, 1.0, 30.0) == pytest.approx(4.0)
    assert adaptive_gain(1e3, 4.0, 1.0, 30.0) == pytest.approx(1.0)
    h = 1e-7
    assert (adaptive_gain(h, 4.0, 1.0, 30.0) - 4.0) / h == pytest.approx(-30.0, rel=1e-5)
    # x = 0.1: 3 exp(-30 * 0.1 / 3) + 1 = 3 / e + 1.
    assert adaptive_gain(0.1, 4.0, 1.0, 30.0) == pytest.approx(3.0 / math.e + 1.0)
    assert adaptive_gain(0.3, 2.0, 2.0, 5.0) == 2.0


def test_state_and_reason_values_match_the_message():
    for s in ServoState:
        assert getattr(ServoStatus, f"STATE_{s.name}") == s.value
    for r in Reason:
        assert getattr(ServoStatus, f"REASON_{r.name}") == r.value
    assert {k for k in dir(ServoStatus) if k.startswith("REASON_")} == {f"REASON_{r.name}" for r in Reason}
    assert set(REASON_TEXT) == set(Reason)
    assert all(REASON_TEXT[r] for r in Reason if r != Reason.NONE)


@pytest.mark.parametrize("changes", [
    {"feature_space": "metres"}, {"interaction": "both"}, {"gain": 0.0}, {"gain": float("nan")},
    {"max_joint_velocity": -1.0}, {"cond_slowdown": 1e4, "cond_halt": 1e3}, {"yu_halt": 0.5},
    {"gain_zero": 0.5, "gain_inf": 1.0}, {"joint_limits": (1.0, 0.0)}, {"resume_factor": 0.5},
])
def test_config_refuses_invalid_values(changes):
    with pytest.raises(ParamError):
        ServoConfig(**changes)
