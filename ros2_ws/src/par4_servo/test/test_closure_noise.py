"""The servo's closure check against the image noise (par4_servo.checks.closure_spread /
closure_problem, the statistic of par4_description.fit_noise): a closure its edges' fits explain
is not refused, a direction off by more than that, or beyond twice the limit, still is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.fit_noise import camera_normals, line_steps, unit_lines
from par4_description.measured import arm_terms, closure_vectors, measured_legs
from par4_servo.checks import closure_problem, closure_spread
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.features import leg_geometry
from par4_servo.goal import goal_from_pose
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
ME = model_edges(PARAMS, None, PARAMS.start_pose)
ALL = np.ones((4, 2), dtype=bool)
SPAN = 0.8
N = 48


def _unit3(p: np.ndarray) -> np.ndarray:
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def _spread(n_c, n_p, valid, residual, count):
    arms = arm_terms(PARAMS, ME.q)
    geom, _, _ = leg_geometry(PARAMS, ME.q, n_c, valid, arms)
    return closure_spread(PARAMS, arms, geom.u_c, n_c, n_p, geom.measured, residual, count, SPAN)


def _extent(n_p: np.ndarray):
    """The samples' centre (4, 2) and length (4,) [px] the servo assumes (closure_spread)."""
    arms = arm_terms(PARAMS, ME.q)
    geom, _, _ = leg_geometry(PARAMS, ME.q, ME.n_c, ALL, arms)
    K = PARAMS.camera.K
    ends = np.stack((arms.A_c, arms.A_c + PARAMS.robot.forearm_lengths[:, None] * geom.u_c), axis=1) @ K.T
    pix = ends[..., :2] / ends[..., 2:3]
    return pix.mean(axis=1), SPAN * np.linalg.norm(pix[:, 1] - pix[:, 0], axis=1)


def test_closure_vectors_are_the_measured_closures():
    """closure_vectors' magnitudes are measured_legs' closures, all legs measured or leg 2 not,
    for normals of the model and of another pose (closures of tens of mm)."""
    arms = arm_terms(PARAMS, ME.q)
    other = model_edges(PARAMS, None, PARAMS.start_pose + np.array([0.01, -0.02, 0.03, 0.1])).n_c
    for n_c in (ME.n_c, other):
        for measured in (None, np.array([True, False, True, True])):
            want = measured_legs(PARAMS, arms, n_c, measured).closure
            got = np.linalg.norm(closure_vectors(PARAMS, arms, n_c, measured), axis=-1)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert max(measured_legs(PARAMS, arms, other).closure) > 0.01
    batch = closure_vectors(PARAMS, arms, np.stack((ME.n_c, other)))  # leading dimensions
    np.testing.assert_allclose(batch[1], closure_vectors(PARAMS, arms, other), atol=1e-15)


def test_closure_spread_matches_monte_carlo_line_fits():
    """Samples spread evenly over each edge's assumed extent with Gaussian offsets, fitted by least
    squares: the RMS change of every chain's closure (legs 2 and 3 against the nacelle legs 1 and 4
    give, so moved by all of their edges) is what closure_spread predicts, within 12 %."""
    p = unit_lines(ME.n_p)
    centre, length = _extent(ME.n_p)
    r = 0.2
    arms = arm_terms(PARAMS, ME.q)
    base = closure_vectors(PARAMS, arms, camera_normals(p, PARAMS.camera.K))
    rng = np.random.default_rng(5)
    s = np.linspace(-0.5, 0.5, N)[:, None]
    dev = []
    for _ in range(300):
        fitted = np.empty_like(p)
        for i in range(4):
            for j in range(2):
                a = p[i, j, :2]
                foot = centre[i] - (a @ centre[i] + p[i, j, 2]) * a  # the centre moved onto the line
                pts = foot + s * length[i] * np.array([-a[1], a[0]]) + rng.normal(scale=r, size=(N, 1)) * a
                m = pts.mean(axis=0)
                nrm = np.linalg.svd(pts - m)[2][1]
                fit = np.array([nrm[0], nrm[1], -(nrm @ m)])
                fitted[i, j] = fit if fit[:2] @ a > 0 else -fit
        dev.append(((closure_vectors(PARAMS, arms, camera_normals(fitted, PARAMS.camera.K)) - base) ** 2).sum(-1))
    rms = np.sqrt(np.mean(dev, axis=0))
    residual = np.full((4, 2), r * math.sqrt((N - 2) / N))  # a fit's RMS residual: n - 2 degrees of freedom
    _, sigma = _spread(ME.n_c, ME.n_p, ALL, residual, np.full((4, 2), N))
    # leg 4 is the nacelle's reference (its ball joint is C4): its closure is 0 by construction
    assert np.all(rms[:3] > 1e-3) and rms[3] < 1e-9 and sigma[3] < 1e-9, (rms, sigma)
    np.testing.assert_allclose(sigma[:3], rms[:3], rtol=0.12)


def _turned(leg: int, closure_mm: float):
    """The model's edges with edge 1 of ``leg`` (0-based) turned about its samples' centre until that
    chain's closure is ``closure_mm``: (n_c, n_p) consistent with each other."""
    centre, _ = _extent(ME.n_p)
    arms = arm_terms(PARAMS, ME.q)
    d_phi, _ = line_steps(unit_lines(ME.n_p), np.repeat(centre[:, None], 2, axis=1))

    def edges(phi: float):
        n_p = ME.n_p.copy()
        n_p[leg, 0] = _unit3(unit_lines(ME.n_p)[leg, 0] + phi * d_phi[leg, 0])
        return camera_normals(n_p, PARAMS.camera.K), n_p

    def closure(phi: float) -> float:
        return measured_legs(PARAMS, arms, edges(phi)[0]).closure[leg]

    lo, hi = 0.0, 1e-3
    while closure(hi) < closure_mm * 1e-3:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if closure(mid) < closure_mm * 1e-3 else (lo, mid)
    return edges(hi)


def _turned_leg2(closure_mm: float):
    return _turned(1, closure_mm)


def _ctl(**cfg) -> Controller:
    return Controller(PARAMS, ServoConfig(max_joint_velocity=100.0, **cfg), goal_from_pose(PARAMS,
                                                                                          PARAMS.scenarios["general"]))


def _residual_for(n_c, n_p, leg: int, times: float) -> np.ndarray:
    """Uniform residuals whose 6 spreads on ``leg``'s chain are ``times`` its closure (sigma is linear
    in the residual)."""
    closure, unit_sigma = _spread(n_c, n_p, ALL, np.ones((4, 2)), np.full((4, 2), N))
    return np.full((4, 2), times * closure[leg] / (6.0 * unit_sigma[leg]))


def test_leg_2_with_a_closure_the_fits_explain_is_used_else_dropped():
    """Leg 2 at 40 mm (beyond the 30 mm limit): used when 6 spreads of the fits are twice that; when
    they are half of it, or without residuals, or with closure_sigmas 0, its edges are not used and
    the servo goes on with the other six (its direction implied by the nacelle, as for a lost leg)."""
    n_c, n_p = _turned_leg2(40.0)
    count = np.full((4, 2), N)
    closure, _ = _spread(n_c, n_p, ALL, np.ones((4, 2)), count)
    assert closure[1] == pytest.approx(0.040, abs=1e-6) and closure[[0, 2, 3]].max() < 0.03
    c = _ctl()
    out = c.step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 1, 2.0), count)
    assert out.state == ServoState.SERVOING and out.used.all(), out.reason
    assert Reason.INCONSISTENT_EDGES not in out.reasons and np.abs(out.qdot).max() > 0.0
    for o in (c.step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 1, 0.5), count), c.step(n_c, n_p, ALL, ME.q),
              _ctl(closure_sigmas=0.0).step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 1, 2.0), count)):
        assert o.state == ServoState.SERVOING and Reason.INCONSISTENT_EDGES in o.reasons, o.reason
        assert not o.used[1].any() and o.used[[0, 2, 3]].all() and np.abs(o.qdot).max() > 0.0
        assert "leg 2: 40.0 mm > 30.0 mm" in o.reason and "leg 2 not used" in o.reason, o.reason
    assert "fits explain" in c.step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 1, 0.5), count).reason


def test_leg_1_with_a_closure_the_fits_explain_is_not_refused():
    """Leg 1 (it gives the nacelle) at 40 mm: servoing with every edge when 6 spreads are twice that,
    the cycle refused (zero velocity) when they are half of it or without residuals."""
    n_c, n_p = _turned(0, 40.0)
    count = np.full((4, 2), N)
    c = _ctl()
    out = c.step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 0, 2.0), count)
    assert out.state == ServoState.SERVOING and out.used.all(), out.reason
    for o in (c.step(n_c, n_p, ALL, ME.q, _residual_for(n_c, n_p, 0, 0.5), count), c.step(n_c, n_p, ALL, ME.q)):
        assert o.state == ServoState.HOLDING and Reason.INCONSISTENT_EDGES in o.reasons, o.reason
        assert "leg 1: 40.0 mm > 30.0 mm" in o.reason and not o.qdot.any(), o.reason


def test_a_wrong_lock_is_still_refused():
    """Leg 1's arm read 10 deg away (its closure 44 mm) with the residuals of clean fits (0.05 px over
    48 samples: 6 spreads are 19 mm) is refused; leg 2's (52 mm) too: dropped, its arm then does not
    reach the nacelle; 70 mm on leg 1 is refused whatever the residuals (the allowance's cap); an
    unknown residual gives the fixed limit alone."""
    c = _ctl()
    count = np.full((4, 2), N)
    clean = np.full((4, 2), 0.05)
    for leg in (0, 1):
        q = ME.q.copy()
        q[leg] += math.radians(10.0)
        out = c.step(ME.n_c, ME.n_p, ALL, q, clean, count)
        assert out.state == ServoState.HOLDING and Reason.INCONSISTENT_EDGES in out.reasons, out.reason
        assert f"leg {leg + 1}" in out.reason and not out.qdot.any(), out.reason
    n_c, n_p = _turned(0, 70.0)
    out = c.step(n_c, n_p, ALL, ME.q, np.full((4, 2), 50.0), count)
    assert out.state == ServoState.HOLDING and "allowance's cap" in out.reason, out.reason
    n_c, n_p = _turned(0, 40.0)
    residual = _residual_for(n_c, n_p, 0, 2.0)
    assert c.step(n_c, n_p, ALL, ME.q, residual, count).state == ServoState.SERVOING
    residual[0, 0] = np.nan  # nothing known of the turned edge: the fixed limit decides
    out = c.step(n_c, n_p, ALL, ME.q, residual, count)
    assert out.state == ServoState.HOLDING and "fits explain" not in out.reason, out.reason
    out = c.step(n_c, n_p, ALL, ME.q, np.full(3, 50.0), count)  # residuals of another shape: fixed limit
    assert out.state == ServoState.HOLDING, out.reason


def test_closure_problem_rule():
    """The rule itself: within the limit always passes, beyond it within k sigma and twice the limit
    (and the hardware ceiling) passes, NaN never does; an infinite sigma is no licence."""
    lim = 0.03

    def legs(c, sigma, sigmas=6.0, **kw):
        return closure_problem(np.array([0.0, c, 0.0, 0.0]), sigma, lim, sigmas, **kw)[0]

    sig = np.full(4, 0.01)
    assert legs(0.029, None) == [] and legs(0.04, None) == [1]
    assert legs(0.059, sig) == [] and legs(0.061, sig) == [1]
    assert "cap" in closure_problem(np.array([0.0, 0.061, 0.0, 0.0]), sig, lim, 6.0)[1]
    assert legs(0.045, sig, ceiling=0.04) == [1]  # the robot file's bound
    assert legs(0.04, np.full(4, 0.006)) == [1] and legs(0.04, np.full(4, np.inf)) == [1]
    assert legs(np.nan, sig) == [1] and legs(0.04, sig, sigmas=0.0) == [1]


# --- edge_weighting: the law trusts an edge by its fit --------------------------------------------
def test_edge_weighting_trusts_a_poorly_fitted_edge_less():
    """At the goal but for a bias on edge (2, 1): with edge_weighting and that edge's residual 10
    times the others' the servo moves less than half as fast as unweighted; without residuals the
    weighted law is the unweighted one; at the goal's own edges it commands nothing."""
    n_c, n_p = _turned_leg2(5.0)  # a few mm at the ball joint: well inside the closure check
    count = np.full((4, 2), N)
    residual = np.full((4, 2), 0.05)
    residual[1, 0] = 0.5
    goal = goal_from_pose(PARAMS, PARAMS.start_pose)
    plain = Controller(PARAMS, ServoConfig(max_joint_velocity=100.0), goal)
    weighted = Controller(PARAMS, ServoConfig(max_joint_velocity=100.0, edge_weighting=True), goal)
    v_plain = plain.step(n_c, n_p, ALL, ME.q, residual, count).twist
    v_weighted = weighted.step(n_c, n_p, ALL, ME.q, residual, count).twist
    assert np.linalg.norm(v_plain) > 0.0
    assert np.linalg.norm(v_weighted) < 0.5 * np.linalg.norm(v_plain), (v_weighted, v_plain)
    np.testing.assert_array_equal(weighted.step(n_c, n_p, ALL, ME.q).twist, plain.step(n_c, n_p, ALL, ME.q).twist)
    out = weighted.step(ME.n_c, ME.n_p, ALL, ME.q, residual, count)
    assert out.state == ServoState.CONVERGED and not out.qdot.any(), out.reason


def test_rough_edge_ratio_weighs_down_only_the_rough_edge():
    """rough_edge_ratio k: an edge whose fit spread is over k times the median edge's weighs k / its
    ratio, every other edge 1 (edge_weighting would weigh every edge by 1 / its spread): with all
    residuals equal, or the rough one within k, the law is the unweighted one; with edge (2, 1) 10
    times rougher than the others the twist is less than half the unweighted one."""
    n_c, n_p = _turned_leg2(5.0)
    count = np.full((4, 2), N)
    goal = goal_from_pose(PARAMS, PARAMS.start_pose)
    plain = Controller(PARAMS, ServoConfig(max_joint_velocity=100.0), goal)
    rough = Controller(PARAMS, ServoConfig(max_joint_velocity=100.0, rough_edge_ratio=3.0), goal)
    residual = np.full((4, 2), 0.05)
    v_plain = plain.step(n_c, n_p, ALL, ME.q, residual, count).twist
    np.testing.assert_allclose(rough.step(n_c, n_p, ALL, ME.q, residual, count).twist, v_plain, rtol=1e-12)
    residual[1, 0] = 0.5
    v_rough = rough.step(n_c, n_p, ALL, ME.q, residual, count).twist
    assert np.linalg.norm(v_rough) < 0.5 * np.linalg.norm(v_plain), (v_rough, v_plain)
    residual[1, 0] = 0.08  # within 3 times the others' (the edges' geometry differs a little)
    np.testing.assert_allclose(rough.step(n_c, n_p, ALL, ME.q, residual, count).twist, v_plain, rtol=1e-12)
    with pytest.raises(ValueError, match="rough_edge_ratio"):
        ServoConfig(rough_edge_ratio=0.5)
