"""Every Jacobian against central finite differences of the geometry (model.md "Differential models").

Step h = 1e-6 on each component of X (m or rad), five-point central stencil; agreement
||J - J_fd|| / ||J_fd|| < 1e-6 per leg (D_inv rows, M_i) or per edge (cL, pL, N), at the start pose
and at 50 seeded random poses of the workspace, with the default camera, with a tilted one, and on
three drawn per-leg geometries (each leg its own P_i, alpha_i, l_i, L_i, H_i, b_i; camera off by
up to 1 deg / 10 mm).
(The three-point stencil's h^2 error alone reaches 3e-6 on pixel normals of lines that pass near the
pixel origin, where p_n is strongly curved: model.md "Control"; the five-point one removes it.)
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from par4_description import geometry as g
from par4_description import interaction as it
from par4_description import lines
from par4_description.camera import CameraModel

H = 1e-6
TOL = 1e-6


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def fd(f, X: np.ndarray) -> np.ndarray:
    """Five-point central differences of f(X) (any shape) w.r.t. X (4,): -> f.shape + (4,).

    df = (8 (f(X + h) - f(X - h)) - (f(X + 2h) - f(X - 2h))) / (12 h), error O(h^4).
    """
    cols = []
    for k in range(4):
        e = np.zeros(4)
        e[k] = H
        cols.append((8.0 * (f(X + e) - f(X - e)) - (f(X + 2 * e) - f(X - 2 * e))) / (12.0 * H))
    return np.stack(cols, axis=-1)


@pytest.fixture(params=["default", "tilted", "perleg0", "perleg1", "perleg2"])
def any_params(request, params, tilted_params, perleg_worlds):
    """The default file, a tilted camera, and three drawn per-leg geometries (conftest.perleg_worlds)."""
    if request.param.startswith("perleg"):
        return perleg_worlds[int(request.param[-1])]
    return params if request.param == "default" else tilted_params


def analytic(p, X):
    """The model's Jacobians from measurement-side quantities (q, edges), as the control uses them."""
    r = p.robot
    q = g.igm(r, X)
    me = lines.model_edges(p, q, X)
    u_c = lines.leg_direction_from_edges(me.n_c)
    u_b = u_c @ p.camera.cRb
    x_e, _, _ = it.x_e_from_measurements(r, q, u_b)
    cL = it.edge_interaction_camera(p, q, me.A_c, u_c, me.n_c, x_e)
    cL_fused, D_inv_fused = it.edge_interaction_camera_dinv(p, q, me.A_c, u_c, me.n_c, x_e)
    pL_fused, D_inv_pixel = it.edge_interaction_pixel_dinv(p, q, me.A_c, u_c, me.n_c, x_e)
    return {
        "me": me,
        "q": q,
        "u_b": u_b,
        "x_e": x_e,
        "D_inv": it.D_inv(r, q, u_b, x_e),
        "M": it.M_matrices(r, q, u_b, x_e),
        "cL": cL,
        "pL": it.edge_interaction_pixel(p, cL, me.n_c),
        "cL_fused": cL_fused,
        "D_inv_fused": D_inv_fused,
        "pL_fused": pL_fused,
        "D_inv_pixel": D_inv_pixel,
    }


def test_jacobians_against_finite_differences(any_params, poses):
    p = any_params
    r = p.robot
    cam = CameraModel(p.camera)
    worst = {"D_inv": 0.0, "M": 0.0, "cL": 0.0, "pL": 0.0, "D_inv_fused": 0.0, "cL_fused": 0.0, "pL_fused": 0.0,
             "D_inv_pixel": 0.0}
    for X in poses:
        a = analytic(p, X)
        J_q = fd(lambda Y: g.igm(r, Y), X)  # (4, 4)
        J_u = fd(lambda Y: g.leg_directions(r, g.igm(r, Y), Y), X)  # (4, 3, 4)
        J_nc = fd(lambda Y: lines.model_edges(p, None, Y, camera=cam).n_c, X)  # (4, 2, 3, 4)
        J_np = fd(lambda Y: lines.model_edges(p, None, Y, camera=cam).n_p, X)
        for i in range(4):
            worst["M"] = max(worst["M"], rel_err(a["M"][i], J_u[i]))
            for k in ("D_inv", "D_inv_fused", "D_inv_pixel"):
                worst[k] = max(worst[k], rel_err(a[k][i], J_q[i]))
            for j in range(2):
                for k, J in (("cL", J_nc), ("pL", J_np), ("cL_fused", J_nc), ("pL_fused", J_np)):
                    worst[k] = max(worst[k], rel_err(a[k][i, j], J[i, j]))
    assert all(v < TOL for v in worst.values()), worst


def test_fused_interactions_equal_the_separate_functions(any_params, poses):
    """edge_interaction_camera_dinv = (edge_interaction_camera, D_inv) and edge_interaction_pixel_dinv
    = (edge_interaction_pixel(edge_interaction_camera), D_inv) to rounding (1e-12 relative per edge /
    per leg), with and without the optional y_b and u_b, at noisy (inconsistent) inputs as well as
    exact ones."""
    p = any_params
    r = p.robot
    rng = np.random.default_rng(5)
    for X in poses:
        a = analytic(p, X)
        q, me = a["q"], a["me"]
        for noise in (0.0, 1e-3):
            n_c = me.n_c + noise * rng.normal(size=me.n_c.shape)
            n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
            u_c = lines.leg_direction_from_edges(n_c)
            u_b = u_c @ p.camera.cRb
            x_e, _, _ = it.x_e_from_measurements(r, q, u_b)
            A_c = me.A_c + noise * rng.normal(size=(4, 3))
            cL = it.edge_interaction_camera(p, q, A_c, u_c, n_c, x_e)
            pL = it.edge_interaction_pixel(p, cL, n_c)
            D = it.D_inv(r, q, u_b, x_e)
            _, y_b, _ = g.arm_frames(r, q)
            for extra in ((), (y_b,), (y_b, u_b)):
                for fused, ref in ((it.edge_interaction_camera_dinv, cL), (it.edge_interaction_pixel_dinv, pL)):
                    L2, D2 = fused(p, q, A_c, u_c, n_c, x_e, *extra)
                    for i in range(4):
                        assert rel_err(D2[i], D[i]) < 1e-12
                        for j in range(2):
                            assert rel_err(L2[i, j], ref[i, j]) < 1e-12


def test_fused_camera_interaction_refuses_a_serial_singularity(params):
    q = g.igm(params.robot, params.start_pose)
    me = lines.model_edges(params, q, params.start_pose)
    _, y_b, _ = g.arm_frames(params.robot, q)
    u_b = y_b.copy()
    u_b[1] = np.cross(y_b[1], params.robot.z_p[1])  # y_p2 . u_2 = 0
    u_b /= np.linalg.norm(u_b, axis=1, keepdims=True)
    u_c = u_b @ params.camera.cRb.T
    with pytest.raises(ValueError, match="leg 2: serial singularity"):
        it.edge_interaction_camera_dinv(params, q, me.A_c, u_c, me.n_c, np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="leg 2: serial singularity"):
        it.edge_interaction_pixel_dinv(params, q, me.A_c, u_c, me.n_c, np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="leg 2: serial singularity"):
        it.D_inv(params.robot, q, u_b, np.array([1.0, 0.0, 0.0]))


def test_G_blocks_give_the_ball_joint_velocities(params, poses):
    r = params.robot
    for X in poses[:10]:
        x_e, _, _ = g.nacelle_frame(X)
        J_B = fd(lambda Y: g.ball_joint_centres(r, Y), X)  # (4, 3, 4)
        assert rel_err(it.G_blocks(r, x_e), J_B) < TOL


def test_error_matrix_against_finite_differences(params, poses):
    """edot = N V with e = s x s*, N = -[s*]x L, in both feature spaces (seed eqs. 43-46)."""
    p = params
    cam = CameraModel(p.camera)
    s_star = lines.model_edges(p, None, p.scenarios["general"]).n_c
    s_star_p = cam.pixel_line_from_camera(s_star)
    for X in poses[:10]:
        a = analytic(p, X)
        for s_of, L, target in (("n_c", a["cL"], s_star), ("n_p", a["pL"], s_star_p)):
            N = it.error_matrix_N(target, L)
            J_e = fd(
                lambda Y, s_of=s_of, target=target: it.edge_error(
                    getattr(lines.model_edges(p, None, Y, camera=cam), s_of), target
                ),
                X,
            )
            for i, j in itertools.product(range(4), range(2)):
                assert rel_err(N[i, j], J_e[i, j]) < TOL


def test_x_e_from_measurements_matches_the_pose(any_params, poses):
    r = any_params.robot
    for X in poses:
        a = analytic(any_params, X)
        x_e, C4, C1 = it.x_e_from_measurements(r, a["q"], a["u_b"])
        assert np.allclose(x_e, g.nacelle_frame(X)[0], atol=1e-12)
        assert np.allclose(C4, X[:3], atol=1e-12)
        assert np.allclose(C1, X[:3] + r.nacelle_rod * g.nacelle_frame(X)[1], atol=1e-12)


def test_D_inv_rows_of_legs_3_4_ignore_rotation(params, poses):
    w = np.array([0.0, 0.0, 0.0, 0.7])
    for X in poses:
        a = analytic(params, X)
        assert np.allclose(a["D_inv"][2:] @ w, 0.0, atol=1e-15)
        assert np.allclose(a["M"][2:] @ w, 0.0, atol=1e-15)
        assert np.allclose(a["cL"][2:] @ w, 0.0, atol=1e-15)
        assert np.all(np.abs(a["D_inv"][:2] @ w) > 1e-3)


def test_M_equals_the_seed_form(params, poses):
    """M_i = (1/L)(I3 - y u^T / (y^T u)) G_i (seed eq. 18) equals the code's (G_i - l y D_inv,i)/L."""
    r = params.robot
    for X in poses[:5]:
        a = analytic(params, X)
        _, y, _ = g.arm_frames(r, a["q"])
        G = it.G_blocks(r, a["x_e"])
        for i in range(4):
            u = a["u_b"][i]
            ref = (np.eye(3) - np.outer(y[i], u) / (y[i] @ u)) @ G[i] / r.forearm_length
            assert np.allclose(a["M"][i], ref, atol=1e-14)


def test_stack_order_and_mask():
    e = np.arange(24.0).reshape(4, 2, 3)
    L = np.arange(96.0).reshape(4, 2, 3, 4)
    assert np.array_equal(it.stack(e), np.arange(24.0))
    i, j, k = 2, 1, 2  # leg 3, edge 2, component z -> row 6 * 2 + 3 * 1 + 2 = 17
    assert it.stack(e)[6 * i + 3 * j + k] == e[i, j, k]
    assert it.stack(L).shape == (24, 4) and np.array_equal(it.stack(L)[17], L[i, j, k])
    mask = np.ones((4, 2), bool)
    mask[1, 0] = mask[3, 1] = False
    se, sL = it.stack(e, mask), it.stack(L, mask)
    assert se.shape == (18,) and sL.shape == (18, 4)
    kept = [(a, b) for a in range(4) for b in range(2) if mask[a, b]]
    assert np.array_equal(se, np.concatenate([e[a, b] for a, b in kept]))
    assert np.array_equal(sL, np.concatenate([L[a, b] for a, b in kept]))
    assert it.stack(e, np.zeros((4, 2), bool)).shape == (0,)
    with pytest.raises(ValueError):
        it.stack(e[:3])
    with pytest.raises(ValueError):
        it.stack(e, np.ones((4, 2)))


def test_skew_and_error():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 2, 3)), rng.normal(size=(4, 2, 3))
    assert np.allclose(np.einsum("ijab,ijb->ija", it.skew(a), b), np.cross(a, b))
    assert np.allclose(it.skew(a[0, 0]) + it.skew(a[0, 0]).T, 0.0)
    assert np.allclose(it.edge_error(a, b), np.cross(a, b))
    assert np.allclose(it.edge_error(a, a), 0.0)


def test_wrong_shapes_raise(params):
    r = params.robot
    q = g.igm(r, params.start_pose)
    with pytest.raises(ValueError, match="u_b"):
        it.D_inv(r, q, np.zeros((3, 3)), np.array([1.0, 0, 0]))
    with pytest.raises(ValueError, match="x_e"):
        it.M_matrices(r, q, np.eye(4, 3), np.zeros(2))
    with pytest.raises(ValueError, match="n_c"):
        it.edge_interaction_camera(params, q, np.zeros((4, 3)), np.eye(4, 3), np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="n_c"):
        it.edge_interaction_camera_dinv(params, q, np.zeros((4, 3)), np.eye(4, 3), np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="y_b"):
        it.edge_interaction_camera_dinv(params, q, np.zeros((4, 3)), np.eye(4, 3), np.zeros((4, 2, 3)), np.zeros(3),
                                        np.zeros(3))
    with pytest.raises(ValueError, match="cL"):
        it.edge_interaction_pixel(params, np.zeros((4, 2, 3)), np.zeros((4, 2, 3)))
    with pytest.raises(ValueError, match="s_star"):
        it.error_matrix_N(np.zeros((4, 3)), np.zeros((4, 2, 3, 4)))
