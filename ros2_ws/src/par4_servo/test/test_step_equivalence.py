"""Controller.step (batched nominal path + general path) against a reference cycle built from the
plain library functions only, as the step was first written (seed eqs. 13, 19-22, 31, 42-48).

Random start poses with noisy edges, random goals, all six (space, interaction) configurations,
masks with dropped edges (including legs 1 / 4), configurations that trigger the singularity
slow-down and halt, saturation and the joint limits, and refused inputs: same state, reasons,
qdot, twist, error, cond as the reference, to rounding.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from par4_description import load_params
from par4_description.camera import CameraModel
from par4_description.geometry import random_poses
from par4_description.interaction import D_inv, edge_error, error_matrix_N
from par4_description.lines import model_edges
from par4_servo.config import FEATURE_SPACES, INTERACTIONS, ServoConfig
from par4_servo.control import Controller
from par4_servo.features import (
    FastConstants,
    check_edges,
    check_edges_all,
    check_joints,
    interaction_matrices,
    leg_geometry,
    leg_geometry_all,
)
from par4_servo.goal import goal_from_pose
from par4_servo.safety import joint_limit_scale, ramp_scale, saturation_scale
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
CAM = CameraModel(PARAMS.camera)
ALL = np.ones((4, 2), dtype=bool)


def reference_step(cfg: ServoConfig, goal, n_c, n_p, valid, q):
    """One cycle from the library functions, N+ by numpy's SVD pseudo-inverse, cond by np.linalg.cond:
    -> (state, reasons, qdot, twist, error, cond). Fresh controller (not converged)."""
    zero = np.zeros(4)
    edges, reason, _ = check_edges(PARAMS, n_c, n_p, valid, cfg.unit_tolerance, cfg.spaces_tolerance)
    if edges is None:
        return ServoState.HOLDING, (reason,), zero, zero, None, 0.0
    qa, reason, _ = check_joints(q)
    if qa is None:
        return ServoState.HOLDING, (reason,), zero, zero, None, 0.0
    geom, reason, _ = leg_geometry(PARAMS, qa, edges.n_c, edges.valid)
    if geom is None:
        return ServoState.HOLDING, (reason,), zero, zero, None, 0.0
    if not geom.closure_error <= cfg.max_closure_error:
        return ServoState.HOLDING, (Reason.INCONSISTENT_EDGES,), zero, zero, None, 0.0
    space = cfg.feature_space
    s, s_star = edges.normals(space), goal.s_star(space)
    used = edges.valid & goal.edges.valid
    reasons = [] if used.all() else [Reason.EDGES_DROPPED]
    L = interaction_matrices(PARAMS, geom, edges.n_c, used, space)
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
    lam = cfg.lambda_of(float(np.linalg.norm(edge_error(edges.n_c, goal.edges.n_c)[used])))
    V = -lam * np.linalg.pinv(N) @ es
    cond = float(np.linalg.cond(N))
    if float(np.linalg.norm(edge_error(edges.n_c, goal.edges.n_c)[used])) < cfg.convergence_threshold:
        return ServoState.CONVERGED, (*reasons, Reason.CONVERGED), zero, zero, e, cond
    Dinv = D_inv(PARAMS.robot, qa, geom.u_b, geom.x_e)
    qdot = Dinv @ V
    yu_min = float(np.min(np.abs((geom.u_b * _y_p(qa)).sum(axis=1))))  # min |y_pi . u_i| (seed eq. 13)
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
    s_lim = joint_limit_scale(qa, qdot * scale, cfg.joint_limits, cfg.joint_limit_horizon)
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


def test_nominal_path_is_taken_and_agrees_with_the_general_one():
    """The batched path serves every all-valid consistent cycle, and gives the general path's output."""
    for space, interaction in itertools.product(FEATURE_SPACES, INTERACTIONS):
        cfg = ServoConfig(feature_space=space, interaction=interaction)
        for goal, n_c, n_p, q, _ in VALID_CASES[1::2]:
            a = Controller(PARAMS, cfg, goal)._step_nominal(n_c, n_p, ALL, q)
            b = Controller(PARAMS, cfg, goal)._step_general(n_c, n_p, ALL, q)
            assert a is not None
            assert (a.state, a.reasons) == (b.state, b.reasons)
            for f in ("qdot", "twist", "error"):
                x, y = getattr(a, f), getattr(b, f)
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * max(1e-12, float(np.abs(y).max())))
            assert a.cond == pytest.approx(b.cond, rel=1e-9) and a.gain == pytest.approx(b.gain, rel=1e-12)
            assert a.error_norm == pytest.approx(b.error_norm, rel=1e-12)
            assert a.error_norm_camera == pytest.approx(b.error_norm_camera, rel=1e-12)


def test_converged_and_latched_the_same_way():
    goal = goal_from_pose(PARAMS, PARAMS.scenarios["general"])
    me = model_edges(PARAMS, None, PARAMS.scenarios["general"])
    for space, interaction in itertools.product(FEATURE_SPACES, INTERACTIONS):
        c = Controller(PARAMS, ServoConfig(feature_space=space, interaction=interaction), goal)
        out = c.step(me.n_c, me.n_p, ALL, me.q)
        assert out.state == ServoState.CONVERGED and c.converged and not out.qdot.any()


def test_fast_checks_accept_exactly_what_check_edges_accepts():
    """check_edges_all returns edges only when check_edges accepts them with every edge valid."""
    const = FastConstants(PARAMS)
    rng = np.random.default_rng(2)
    me = model_edges(PARAMS, None, PARAMS.start_pose)
    for _ in range(200):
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
        ref, _, _ = check_edges(PARAMS, n_c, n_p, ALL)
        with np.errstate(all="ignore"):
            fast = check_edges_all(const, n_c, n_p, ALL)
        assert (fast is None) == (ref is None), kind
    assert check_edges_all(const, me.n_c, me.n_p, ~np.eye(4, 2, dtype=bool)) is None  # an invalid edge
    assert check_edges_all(const, me.n_c[:3], me.n_p, ALL) is None


def test_fast_leg_geometry_equals_leg_geometry():
    const = FastConstants(PARAMS)
    for _, n_c, _, q, _ in VALID_CASES:
        ref, _, _ = leg_geometry(PARAMS, q, n_c, ALL)
        u_c, u_b, A_c, x_e, y_b, closure = leg_geometry_all(const, q, n_c)
        for a, b in ((u_c, ref.u_c), (u_b, ref.u_b), (A_c, ref.A_c), (x_e, ref.x_e), (y_b, _y_p(q))):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
        assert closure == pytest.approx(ref.closure_error, rel=1e-9, abs=1e-12)  # [m]; exact data: rounding
    # Parallel edges: no leg direction; the general path reports why.
    n_c = CASES[0][1].copy()
    n_c[2] = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    with np.errstate(all="ignore"):
        assert leg_geometry_all(const, CASES[0][3], n_c) is None
        assert leg_geometry(PARAMS, CASES[0][3], n_c, ALL)[1] == Reason.MODEL_ERROR
