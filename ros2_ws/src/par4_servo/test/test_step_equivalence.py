"""Controller.step against a reference cycle built from the plain model functions of
par4_description only (seed eqs. 13, 19-22, 31, 42-48): no function of par4_servo.features and none
of the batched forms (par4_description.measured, interaction.*_dinv) the controller runs on.

Random start poses with noisy edges, random goals, all six (space, interaction) configurations,
masks with dropped edges (including legs 1 / 4), configurations that trigger the singularity
slow-down and halt, saturation and the joint limits, and refused inputs: same state, reasons,
qdot, twist, error, cond as the reference, to rounding.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from par4_description import load_params
from par4_description.camera import CameraModel
from par4_description.geometry import leg_ends, random_poses
from par4_description.interaction import (
    D_inv,
    edge_error,
    edge_interaction_camera,
    edge_interaction_pixel,
    error_matrix_N,
    x_e_from_measurements,
)
from par4_description.lines import leg_direction_from_edges, model_edges
from par4_servo.config import FEATURE_SPACES, INTERACTIONS, ServoConfig
from par4_servo.control import Controller
from par4_servo.features import check_edges, leg_geometry
from par4_servo.goal import goal_from_pose
from par4_servo.safety import joint_limit_scale, ramp_scale, saturation_scale
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
CAM = CameraModel(PARAMS.camera)
ALL = np.ones((4, 2), dtype=bool)
SAFE_PAIR = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def reference_check(n_c, n_p, valid, unit_tol: float = 1e-6, spaces_tol: float = 1e-6) -> Reason:
    """The edge checks written out with numpy: NaN anywhere, |n| != 1, c_n != K^T p_n / |K^T p_n| (seed eq. 2)."""
    if not (np.isfinite(n_c).all() and np.isfinite(n_p).all()):
        return Reason.NON_FINITE_INPUT
    if (valid & ((np.abs(np.linalg.norm(n_c, axis=-1) - 1.0) > unit_tol)
                 | (np.abs(np.linalg.norm(n_p, axis=-1) - 1.0) > unit_tol))).any():
        return Reason.NON_UNIT_NORMAL
    with np.errstate(all="ignore"):
        gap = np.linalg.norm(n_c - CAM.camera_line_from_pixel(n_p), axis=-1)
    if (valid & ~(gap <= spaces_tol)).any():
        return Reason.SPACES_DISAGREE
    return Reason.NONE


def reference_geometry(q, n_c, valid):
    """(A_c, u_c, u_b, x_e, closure) from the joints and the edges (seed eqs. 5-6, 19-22), or a Reason."""
    robot, cam = PARAMS.robot, PARAMS.camera
    both = valid.all(axis=1)
    if not (both[0] and both[3]):
        return Reason.NACELLE_UNMEASURED
    u_c = leg_direction_from_edges(np.where(both[:, None, None], n_c, SAFE_PAIR))
    u_b = u_c @ cam.cRb
    x_e, C4, _ = x_e_from_measurements(robot, q, u_b)
    A, B = leg_ends(robot, q, np.array([*C4, math.atan2(x_e[1], x_e[0])]))
    d = B[:, 0] - A[:, 0]
    length = np.linalg.norm(d, axis=1)
    closure = np.where(both, np.linalg.norm(d - robot.forearm_lengths[:, None] * u_b, axis=1),
                       np.abs(length - robot.forearm_lengths)).max()
    u_b = np.where(both[:, None], u_b, d / length[:, None])
    return A[:, 0] @ cam.cRb.T + cam.ctb, u_b @ cam.cRb.T, u_b, x_e, closure


def reference_L(q, A_c, u_c, x_e, n_c, used, space):
    n = np.where(used[..., None], n_c, SAFE_PAIR)
    with np.errstate(all="ignore"):
        L = edge_interaction_camera(PARAMS, q, A_c, u_c, n, x_e)
        if space == "pixel":
            L = edge_interaction_pixel(PARAMS, L, n)
    return np.where(used[..., None, None], L, 0.0)


def reference_step(cfg: ServoConfig, goal, n_c, n_p, valid, q):
    """One cycle from the plain functions, N+ by numpy's SVD pseudo-inverse, cond by np.linalg.cond:
    -> (state, reasons, qdot, twist, error, cond). Fresh controller (not converged)."""
    zero = np.zeros(4)
    reason = reference_check(n_c, n_p, valid, cfg.unit_tolerance, cfg.spaces_tolerance)
    if reason != Reason.NONE:
        return ServoState.HOLDING, (reason,), zero, zero, None, 0.0
    geom = reference_geometry(q, n_c, valid)
    if isinstance(geom, Reason):
        return ServoState.HOLDING, (geom,), zero, zero, None, 0.0
    A_c, u_c, u_b, x_e, closure = geom
    if not closure <= cfg.max_closure_error:
        return ServoState.HOLDING, (Reason.INCONSISTENT_EDGES,), zero, zero, None, 0.0
    space = cfg.feature_space
    s, s_star = (n_c, goal.edges.n_c) if space == "camera" else (n_p, goal.edges.n_p)
    used = valid & goal.edges.valid
    reasons = [] if used.all() else [Reason.EDGES_DROPPED]
    L = reference_L(q, A_c, u_c, x_e, n_c, used, space)
    if cfg.interaction == "desired":
        L = goal.L_star(space)
    elif cfg.interaction == "mean":
        L = 0.5 * (L + goal.L_star(space))
    e = np.where(used[..., None], edge_error(s, s_star), 0.0)
    N = error_matrix_N(s_star, L)[used].reshape(-1, 4)
    es = e[used].reshape(-1)
    if N.shape[0] < 4:
        return ServoState.HOLDING, (*reasons, Reason.RANK_DEFICIENT), zero, zero, e, 0.0
    if np.linalg.matrix_rank(N) < 4:
        why = Reason.HALT_FOR_SINGULARITY if used.all() else Reason.RANK_DEFICIENT
        return ServoState.HOLDING, (*reasons, why), zero, zero, e, 0.0
    lam = cfg.lambda_of(float(np.linalg.norm(edge_error(n_c, goal.edges.n_c)[used])))
    V = -lam * np.linalg.pinv(N) @ es
    cond = float(np.linalg.cond(N))
    if float(np.linalg.norm(edge_error(n_c, goal.edges.n_c)[used])) < cfg.convergence_threshold:
        return ServoState.CONVERGED, (*reasons, Reason.CONVERGED), zero, zero, e, cond
    Dinv = D_inv(PARAMS.robot, q, u_b, x_e)
    qdot = Dinv @ V
    yu_min = float(np.min(np.abs((u_b * _y_p(q)).sum(axis=1))))  # min |y_pi . u_i| (seed eq. 13)
    s_sing = min(ramp_scale(cond, cfg.cond_slowdown, cfg.cond_halt), ramp_scale(yu_min, cfg.yu_slowdown, cfg.yu_halt))
    if s_sing <= 0.0:
        return ServoState.HOLDING, (*reasons, Reason.HALT_FOR_SINGULARITY), zero, zero, e, cond
    if s_sing < 1.0:
        reasons.append(Reason.DECELERATE_FOR_SINGULARITY)
    scale = s_sing
    s_sat = saturation_scale(qdot, cfg.max_joint_velocity / scale)
    if s_sat < 1.0:
        reasons.append(Reason.VELOCITY_SATURATED)
        scale *= s_sat
    s_lim = joint_limit_scale(q, qdot * scale, cfg.joint_limits, cfg.joint_limit_horizon)
    if s_lim <= 0.0:
        return ServoState.HOLDING, (*reasons, Reason.HALT_FOR_JOINT_BOUND), zero, zero, e, cond
    if s_lim < 1.0:
        reasons.append(Reason.DECELERATE_FOR_JOINT_BOUND)
        scale *= s_lim
    return ServoState.SERVOING, tuple(reasons), qdot * scale, V * scale, e, cond


def _y_p(q: np.ndarray) -> np.ndarray:
    """y_pi (4, 3) in F_b (seed Sec. II), written out independently of the library."""
    a = PARAMS.robot.alpha
    return np.stack((-np.sin(q) * np.cos(a), -np.sin(q) * np.sin(a), -np.cos(q)), axis=-1)


def _noisy_edges(X: np.ndarray, sigma: float, rng: np.random.Generator):
    me = model_edges(PARAMS, None, X)
    n_c = me.n_c + sigma * rng.normal(size=(4, 2, 3))
    n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
    return n_c, CAM.pixel_line_from_camera(n_c), me.q


def _cases():
    rng = np.random.default_rng(11)
    starts = random_poses(PARAMS, 12, rng, min_axis_distance=0.05)
    goals = random_poses(PARAMS, 12, rng, min_axis_distance=0.05)
    masks = [ALL]
    for legs in ((1,), (2,), (1, 2), (0,), (3,)):
        m = ALL.copy()
        for i in legs:
            m[i, rng.integers(2)] = False
        masks.append(m)
    for k, (X0, Xg) in enumerate(zip(starts, goals, strict=True)):
        try:
            goal = goal_from_pose(PARAMS, Xg)
        except ValueError:
            continue
        n_c, n_p, q = _noisy_edges(X0, (0.0, 1e-5, 1e-4)[k % 3], rng)
        yield goal, n_c, n_p, q, masks[k % len(masks)]
        yield goal, n_c, n_p, q, ALL
    # Refused: a NaN, and edges of another pose than the joints' (closure error).
    bad = n_c.copy()
    bad[1, 0, 2] = np.nan
    yield goal, bad, n_p, q, ALL
    n_c2, n_p2, _ = _noisy_edges(starts[0], 0.0, rng)
    yield goal, n_c2, n_p2, q, ALL


CASES = list(_cases())
VALID_CASES = CASES[:-2]  # the last two are refused
CONFIG_VARIANTS = {
    "default": {},
    "constant gain, no saturation": dict(adaptive=False, gain=0.5, max_joint_velocity=100.0),
    "singularity ramps low": dict(cond_slowdown=20.0, cond_halt=60.0, yu_slowdown=0.9, yu_halt=0.1),
    "tight joint limits": dict(joint_limits=(0.3, 1.0), joint_limit_horizon=0.5),
}


def _compare(out, ref, where: str) -> None:
    state, reasons, qdot, twist, e, cond = ref
    assert out.state == state, where
    assert out.reasons == reasons, where
    scale = max(1e-12, float(np.abs(qdot).max()))
    np.testing.assert_allclose(out.qdot, qdot, rtol=0, atol=1e-9 * scale, err_msg=where)
    np.testing.assert_allclose(out.twist, twist, rtol=0, atol=1e-9 * max(1e-12, float(np.abs(twist).max())),
                               err_msg=where)
    if e is not None:
        np.testing.assert_allclose(out.error, e, rtol=0, atol=1e-14, err_msg=where)
    if state in (ServoState.SERVOING, ServoState.CONVERGED) or Reason.HALT_FOR_SINGULARITY in reasons:
        assert out.cond == pytest.approx(cond, rel=1e-8), where


@pytest.mark.parametrize("variant", list(CONFIG_VARIANTS))
@pytest.mark.parametrize(("space", "interaction"), list(itertools.product(FEATURE_SPACES, INTERACTIONS)))
def test_step_equals_the_reference(space, interaction, variant):
    cfg = ServoConfig(feature_space=space, interaction=interaction, **CONFIG_VARIANTS[variant])
    states = set()
    for k, (goal, n_c, n_p, q, valid) in enumerate(CASES):
        out = Controller(PARAMS, cfg, goal).step(n_c, n_p, valid, q)
        _compare(out, reference_step(cfg, goal, n_c, n_p, valid, q), f"case {k}, valid {valid.astype(int).tolist()}")
        states.add((out.state, out.reasons))
    assert len(states) >= 2  # the cases reach more than one outcome


def test_converged_and_latched_the_same_way():
    goal = goal_from_pose(PARAMS, PARAMS.scenarios["general"])
    me = model_edges(PARAMS, None, PARAMS.scenarios["general"])
    for space, interaction in itertools.product(FEATURE_SPACES, INTERACTIONS):
        c = Controller(PARAMS, ServoConfig(feature_space=space, interaction=interaction), goal)
        out = c.step(me.n_c, me.n_p, ALL, me.q)
        assert out.state == ServoState.CONVERGED and c.converged and not out.qdot.any()


def test_check_edges_refuses_what_the_plain_checks_refuse():
    """check_edges (quadratic forms of (c_n, p_n) in two matmuls) against the numpy checks, around
    the unit and spaces tolerances, with NaN, inf and zero normals, with every edge valid or one not."""
    rng = np.random.default_rng(2)
    me = model_edges(PARAMS, None, PARAMS.start_pose)
    kinds = set()
    for _ in range(300):
        n_c, n_p = me.n_c.copy(), me.n_p.copy()
        kind = rng.integers(6)
        i, j, k = rng.integers(4), rng.integers(2), rng.integers(3)
        if kind == 0:
            n_c[i, j] *= 1.0 + rng.choice([0.5e-6, 3e-6])  # around the unit tolerance
        elif kind == 1:
            n_p[i, j] *= 1.0 - rng.choice([0.5e-6, 3e-6])
        elif kind == 2:  # rotate c_n away from K^T p_n around the spaces tolerance
            d = np.cross(n_c[i, j], rng.normal(size=3))
            n_c[i, j] += rng.choice([0.3e-6, 3e-6]) * d / np.linalg.norm(d)
            n_c[i, j] /= np.linalg.norm(n_c[i, j])
        elif kind == 3:
            (n_c if rng.integers(2) else n_p)[i, j, k] = rng.choice([np.nan, np.inf, -np.inf])
        elif kind == 4:
            n_p[i, j] = 0.0
        valid = ALL.copy()
        if rng.integers(3) == 0:
            valid[i, j] = False  # the spoilt edge marked invalid: only NaN still refuses it
        with np.errstate(all="ignore"):
            edges, reason, _ = check_edges(PARAMS, n_c, n_p, valid)
        ref = reference_check(n_c, n_p, valid)
        assert reason == ref and (edges is None) == (ref != Reason.NONE), (kind, valid.all())
        kinds.add(ref)
    assert kinds == {Reason.NONE, Reason.NON_FINITE_INPUT, Reason.NON_UNIT_NORMAL, Reason.SPACES_DISAGREE}
    assert check_edges(PARAMS, me.n_c[:3], me.n_p, ALL)[1] == Reason.MALFORMED_EDGES


def test_parallel_edges_are_a_model_error():
    """Two equal edge normals give no leg direction: the geometry stage says why."""
    n_c, q = CASES[0][1].copy(), CASES[0][3]
    n_c[2] = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    with np.errstate(all="ignore"):
        geom, reason, _ = leg_geometry(PARAMS, q, n_c, ALL)
    assert geom is None and reason == Reason.MODEL_ERROR
