"""Differential models and edge interaction matrices (seed eqs. 13-18, 19-22, 24-42, 43-46).

V = (xdot, ydot, zdot, omega_z) is the velocity of C4 in F_b (omega_z about z_e = z_b).
Vectors named ``*_b`` are in F_b, ``*_c`` in F_c; edge normals are in F_c (``n_c``) or pixels
(``n_p``). The geometry-side quantities (D_inv, G_i, M_i) are in F_b; the edge Jacobians map V
(F_b) to the time derivative of normals expressed in F_c or in pixels.

Stacking order (:func:`stack`): leg-major, then edge, then component: row 6 (i-1) + 3 (j-1) + k.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from ._arrays import _SKEW_OF, as_array, cross, skew_of
from .geometry import _arm_xy

if TYPE_CHECKING:
    from .params import Par4Params, RobotParams

__all__ = [
    "skew",
    "G_blocks",
    "D_inv",
    "M_matrices",
    "x_e_from_measurements",
    "edge_interaction_camera",
    "edge_interaction_camera_dinv",
    "edge_interaction_pixel",
    "edge_interaction_pixel_dinv",
    "edge_error",
    "error_matrix_N",
    "stack",
]

_I3 = np.eye(3)
_ONES3 = np.ones(3)
_MINUS_SKEW_OF = -_SKEW_OF  # (u @ _MINUS_SKEW_OF).reshape(..., 3, 3) = [-u]x
_EZ = np.array([0.0, 0.0, 1.0])


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices: (..., 3) -> (..., 3, 3), skew(a) @ b = a x b."""
    v = np.asarray(v, dtype=float)
    if v.ndim < 1 or v.shape[-1] != 3:
        raise ValueError(f"v: expected shape (..., 3), got {v.shape}")
    return skew_of(v)


def G_blocks(robot: RobotParams, x_e: np.ndarray) -> np.ndarray:
    """Velocity of the ball-joint centres B_i: Bdot_i = G_i V, G_i = [I3 | -eps_i h x_e] (seed eqs. 10-12).

    x_e (3,) in F_b -> (4, 3, 4).
    """
    return _G(robot, as_array(x_e, (3,), "x_e"))


def _check_u(u_b: np.ndarray) -> np.ndarray:
    return as_array(u_b, (4, 3), "u_b")


_G_TEMPLATE = np.zeros((4, 3, 4))
_G_TEMPLATE[:, :, :3] = _I3


def _G(robot: RobotParams, x_e: np.ndarray) -> np.ndarray:
    G = _G_TEMPLATE.copy()
    G[:, :, 3] = -robot.eps_h[:, None] * x_e
    return G


def _dinv(robot: RobotParams, q: np.ndarray, u: np.ndarray, x_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(D_inv (4, 4), y_p (4, 3)) for checked inputs, all in F_b (seed eq. 13)."""
    _, y_p = _arm_xy(robot, q)
    den = robot.arm_lengths * (y_p * u).sum(axis=1)
    if not (np.abs(den) > 1e-12).all():
        i = int(np.argmin(np.abs(den)))
        raise ValueError(f"leg {i + 1}: serial singularity (arm and forearm aligned, l y_p.u = {den[i]:.3g})")
    out = np.empty((4, 4))
    out[:, :3] = u
    out[:, 3] = -robot.eps_h * (u @ x_e)
    out /= den[:, None]
    return out, y_p


def _m_from_dinv(robot: RobotParams, Dinv: np.ndarray, y_p: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """M_i = (G_i - l_i y_pi D_inv,i) / L_i, the same as seed eq. (18) (seed eq. 12 with qdot = D_inv V)."""
    l_i, L_i = robot.arm_lengths[:, None, None], robot.forearm_lengths[:, None, None]
    return (_G(robot, x_e) - l_i * y_p[:, :, None] * Dinv[:, None, :]) / L_i


def D_inv(robot: RobotParams, q: np.ndarray, u_b: np.ndarray, x_e_b: np.ndarray) -> np.ndarray:
    """Differential inverse kinematic model qdot = D_inv V (seed eqs. 13-15).

    Row i: u_i^T G_i / (l_i y_pi^T u_i) = (u_i^T, -eps_i h u_i^T x_e) / (l_i y_pi^T u_i).
    q (4,), u_b (4, 3) unit leg directions in F_b, x_e_b (3,) in F_b -> (4, 4).
    Raises ValueError at a serial singularity of a leg (y_pi^T u_i = 0).
    """
    q = as_array(q, (4,), "q")
    Dinv, _ = _dinv(robot, q, _check_u(u_b), as_array(x_e_b, (3,), "x_e_b"))
    return Dinv


def M_matrices(robot: RobotParams, q: np.ndarray, u_b: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """Leg-direction Jacobians udot_i = M_i V in F_b (seed eqs. 16-18; the seed's (I3 - eps h x_e) is G_i).

    M_i = (1/L_i) (I3 - y_pi u_i^T / (y_pi^T u_i)) G_i = (G_i - l_i y_pi D_inv,i) / L_i.
    q (4,), u_b (4, 3), x_e (3,) in F_b -> (4, 3, 4). In F_c: cM_i = cRb M_i.
    """
    q = as_array(q, (4,), "q")
    x_e = as_array(x_e, (3,), "x_e")
    Dinv, y_p = _dinv(robot, q, _check_u(u_b), x_e)
    return _m_from_dinv(robot, Dinv, y_p, x_e)


def x_e_from_measurements(
    robot: RobotParams, q: np.ndarray, u_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nacelle direction from the joints and the measured leg directions only (seed eqs. 19-22).

    B_i1 = A_i1(q) + L_i u_i (seed eqs. 21-22), C4 = B_41 + (H_4/2) z_p4 - b_4 (eq. 19),
    C1 = B_11 + (H_1/2) z_p1 - b_1 (eq. 20), y_e = (C1 - C4) / |C1 - C4|, x_e = y_e x z_e.
    The (H_i/2) z_p terms cancel: C_k = P_i + l_i x_pi + L_i u_i - b_i. x_e is normalised (a no-op on
    exact data; with noisy u it is the unit horizontal vector). The FGM is never used.
    q (4,), u_b (4, 3) in F_b -> (x_e (3,), C4 (3,), C1 (3,)) in F_b.
    """
    u = _check_u(u_b)
    x_p, _ = _arm_xy(robot, as_array(q, (4,), "q"))
    B = robot.P + robot.arm_lengths[:, None] * x_p + robot.forearm_lengths[:, None] * u - robot.b  # rows 0, 3: C1, C4
    C1, C4 = B[0], B[3]
    d = C1 - C4
    x_e = np.array([d[1], -d[0], 0.0])  # (C1 - C4) x z_e, then normalised
    x_e /= np.sqrt(x_e[0] * x_e[0] + x_e[1] * x_e[1])
    return x_e, C4, C1


def edge_interaction_camera(
    params: Par4Params,
    q: np.ndarray,
    A_c: np.ndarray,
    u_c: np.ndarray,
    n_c: np.ndarray,
    x_e_b: np.ndarray,
) -> np.ndarray:
    """Edge interaction matrices c_n^j dot = cL_i^j V (seed eqs. 32-42, as in model.md).

    With w = u_i x n^j (all in F_c):
    Q = -l_i w (y_pi^T n^j) / (A_i1^T w), R = -(I3 - w A_i1^T / (A_i1^T w)) u_i n^jT,
    cL_i^j = Q D_inv,i + R cRb M_i.
    q (4,), A_c (4, 3) points A_i1 in F_c, u_c (4, 3), n_c (4, 2, 3), x_e_b (3,) in F_b -> (4, 2, 3, 4).
    R is rank one: R M = -r (n^T M) with r = u - w (A.u) / (A.w), which is what is computed.
    """
    q = as_array(q, (4,), "q")
    A_c = as_array(A_c, (4, 3), "A_c")
    u_c = as_array(u_c, (4, 3), "u_c")
    n_c = as_array(n_c, (4, 2, 3), "n_c")
    x_e = as_array(x_e_b, (3,), "x_e_b")
    robot = params.robot
    cRb = params.camera.cRb
    Dinv, y_b = _dinv(robot, q, u_c @ cRb, x_e)  # u_b = bRc u_c, row-wise
    M_c = cRb @ _m_from_dinv(robot, Dinv, y_b, x_e)  # (4, 3, 4)
    y_c = y_b @ cRb.T
    w = cross(u_c[:, None, :], n_c)  # (4, 2, 3)
    Aw = (w @ A_c[:, :, None])[..., 0]  # (4, 2)
    yn = (n_c @ y_c[:, :, None])[..., 0]  # (4, 2)
    Q = (-robot.arm_lengths[:, None] * yn / Aw)[..., None] * w  # (4, 2, 3)
    Au = (A_c * u_c).sum(axis=1)  # (4,)
    r = u_c[:, None, :] - w * (Au[:, None] / Aw)[..., None]  # (4, 2, 3)
    nM = n_c @ M_c  # (4, 2, 4)
    return Q[..., None] * Dinv[:, None, None, :] - r[..., None] * nM[:, :, None, :]


def edge_interaction_camera_dinv(
    params: Par4Params,
    q: np.ndarray,
    A_c: np.ndarray,
    u_c: np.ndarray,
    n_c: np.ndarray,
    x_e_b: np.ndarray,
    y_b: np.ndarray | None = None,
    u_b: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """cL_i^j (seed eqs. 32-42) and D_inv (seed eq. 13) together, batched over the 8 edges.

    The same values as ``(edge_interaction_camera(params, q, A_c, u_c, n_c, x_e_b),
    D_inv(params.robot, q, u_c @ cRb, x_e_b))`` to rounding, with D_inv computed once and M_i never
    formed: with n_b = bRc n, n^T cM_i = (g - l_i (y_pi^T n_b) D_inv,i) / L_i where
    g = n_b^T G_i = (n_b^T, -eps_i h n_b^T x_e) (seed eqs. 12, 18), so that

        cL_i^j = l_i (y_pi^T n_b) (r / L_i - w / (A^T w)) D_inv,i - r g / L_i,   r = u - w (A^T u) / (A^T w),

    i.e. cL_i^j = [r w] [c; d] (3 x 2 times 2 x 4) with c = l_i (y_pi^T n_b) D_inv,i / L_i - g / L_i and
    d = -l_i (y_pi^T n_b) D_inv,i / (A^T w).
    Arguments as :func:`edge_interaction_camera`; y_b (4, 3): the arms' y_pi in F_b at q if the
    caller has them (computed from q otherwise); u_b (4, 3): u_c @ cRb if the caller has it.
    -> (cL (4, 2, 3, 4), D_inv (4, 4)).
    Raises ValueError at a serial singularity of a leg, as :func:`D_inv`.
    """
    rw, cd, Dinv = _camera_factors(params, q, A_c, u_c, n_c, x_e_b, y_b, u_b)
    return rw @ cd, Dinv


def edge_interaction_pixel_dinv(
    params: Par4Params,
    q: np.ndarray,
    A_c: np.ndarray,
    u_c: np.ndarray,
    n_c: np.ndarray,
    x_e_b: np.ndarray,
    y_b: np.ndarray | None = None,
    u_b: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """pL_i^j = pJ_c cL_i^j (seed eqs. 24-31) and D_inv (seed eq. 13) together.

    The same values as ``(edge_interaction_pixel(params, cL, n_c), D_inv)`` with cL, D_inv from
    :func:`edge_interaction_camera_dinv`, to rounding; pJ_c is applied to the 3 x 2 factor [r w]
    of cL = [r w] [c; d], so cL itself is never formed. Same arguments.
    -> (pL (4, 2, 3, 4), D_inv (4, 4)).
    """
    rw, cd, Dinv = _camera_factors(params, q, A_c, u_c, n_c, x_e_b, y_b, u_b)
    return _pixel_jacobian_times(params, n_c, rw) @ cd, Dinv


def _camera_factors(params, q, A_c, u_c, n_c, x_e_b, y_b, u_b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """([r w] (4, 2, 3, 2), [c; d] (4, 2, 2, 4), D_inv (4, 4)): cL = [r w] @ [c; d] (see
    :func:`edge_interaction_camera_dinv`), inputs checked here."""
    q = as_array(q, (4,), "q")
    A_c = as_array(A_c, (4, 3), "A_c")
    u_c = as_array(u_c, (4, 3), "u_c")
    n_c = as_array(n_c, (4, 2, 3), "n_c")
    x_e = as_array(x_e_b, (3,), "x_e_b")
    robot = params.robot
    cRb, cRb_over_L, lcRbT, neg_eps_h, neg_eps_h_over_L, arm, inv_fore = _fused_constants(params)
    y_b = _arm_xy(robot, q)[1] if y_b is None else as_array(y_b, (4, 3), "y_b")
    u_b = u_c @ cRb if u_b is None else as_array(u_b, (4, 3), "u_b")
    den = ((u_b * y_b) @ _ONES3) * arm  # l_i y_pi^T u_i
    d0, d1, d2, d3 = den.tolist()
    if not (abs(d0) > 1e-12 and abs(d1) > 1e-12 and abs(d2) > 1e-12 and abs(d3) > 1e-12):  # NaN refused too
        i = int(np.argmin(np.abs(den)))
        raise ValueError(f"leg {i + 1}: serial singularity (arm and forearm aligned, l y_p.u = {den[i]:.3g})")
    Dinv = np.empty((4, 4))
    Dinv[:, :3] = u_b
    np.multiply(neg_eps_h, u_b @ x_e, out=Dinv[:, 3])
    Dinv /= den[:, None]
    # One matmul gives, per edge: g / L_i = n_b^T G_i / L_i (4), l_i y_pi^T n_b, w = u x n^j = [-u]x^T n^j (3).
    W = np.empty((4, 3, 8))
    W[:, :, :3] = cRb_over_L
    np.multiply(neg_eps_h_over_L, cRb @ x_e, out=W[:, :, 3])
    W[:, :, 4] = (y_b[:, None, :] @ lcRbT)[:, 0]
    W[:, :, 5:] = (u_c @ _MINUS_SKEW_OF).reshape(4, 3, 3)  # [-u]x
    T = n_c @ W  # (4, 2, 8)
    w = T[..., 5:]
    ly = T[..., 4:5]  # l y_pi^T n
    neg_inv_Aw = -1.0 / (w @ A_c[:, :, None])  # (4, 2, 1)
    # cL = r (l_i y^T n / L_i D_inv,i - g / L_i) - w (l_i y^T n / (A^T w)) D_inv,i = [r w] @ [c; d], batched.
    rw = np.empty((4, 2, 3, 2))
    rw[..., 1] = w
    np.add(u_c[:, None, :], w * (((A_c * u_c) @ _ONES3)[:, None, None] * neg_inv_Aw), out=rw[..., 0])
    cd = np.empty((4, 2, 2, 4))
    Di = Dinv[:, None, :]
    np.subtract((ly * inv_fore) * Di, T[..., :4], out=cd[:, :, 0])
    np.multiply(ly * neg_inv_Aw, Di, out=cd[:, :, 1])
    return rw, cd, Dinv


def _pixel_jacobian_times(params: Par4Params, n_c: np.ndarray, X: np.ndarray) -> np.ndarray:
    """pJ_c X for per-edge X (4, 2, 3, k), pJ_c = |K^T p_n| (I3 - p_n p_n^T) K^-T (seed eqs. 24-31),
    p_n = K^-T c_n / |K^-T c_n| and |K^T p_n| = 1 / |K^-T c_n|."""
    Kinv = params.camera.K_inv
    raw = n_c @ Kinv  # row-wise K^-T n
    inv_norm = (1.0 / np.sqrt((raw * raw) @ _ONES3))[..., None]  # (4, 2, 1)
    p = raw * inv_norm
    KX = Kinv.T @ X  # K^-T X, (4, 2, 3, k)
    return (KX - p[..., None] * (p[:, :, None, :] @ KX)) * inv_norm[..., None]


@functools.lru_cache(maxsize=16)
def _fused_constants(params: Par4Params) -> tuple[np.ndarray, ...]:
    """cRb, cRb / L_i (4, 3, 3), l_i cRb^T (4, 3, 3), -eps h (4,), -eps h / L_i (4, 1), l_i (4,),
    1 / L_i (4, 1, 1) for :func:`edge_interaction_camera_dinv`."""
    robot, cRb = params.robot, params.camera.cRb
    fore, arm = robot.forearm_lengths, robot.arm_lengths
    return (cRb, cRb[None] / fore[:, None, None], arm[:, None, None] * cRb.T[None], -robot.eps_h,
            (-robot.eps_h / fore)[:, None], arm.copy(), (1.0 / fore)[:, None, None])


def edge_interaction_pixel(params: Par4Params, cL: np.ndarray, n_c: np.ndarray) -> np.ndarray:
    """Pixel edge interaction matrices pL_i^j = pJ_c cL_i^j (seed eqs. 24-31).

    pJ_c = |K^T p_n| (I3 - p_n p_n^T) K^-T, p_n = K^-T c_n / |K^-T c_n| (and |K^T p_n| = 1 / |K^-T c_n|).
    cL (4, 2, 3, 4), n_c (4, 2, 3) unit -> (4, 2, 3, 4).
    """
    cL = as_array(cL, (4, 2, 3, 4), "cL")
    n_c = as_array(n_c, (4, 2, 3), "n_c")
    return _pixel_jacobian_times(params, n_c, cL)


def edge_error(s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
    """Geodesic edge errors e_ij = s_ij x s*_ij (seed eq. 43): (4, 2, 3), (4, 2, 3) -> (4, 2, 3)."""
    s = as_array(s, (4, 2, 3), "s")
    s_star = as_array(s_star, (4, 2, 3), "s_star")
    return cross(s, s_star)


def error_matrix_N(s_star: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Error Jacobians edot_ij = N_ij V, N_ij = -[s*_ij]x L_ij (seed eqs. 44-46).

    s_star (4, 2, 3), L (4, 2, 3, 4) (cL or pL, same space as s*) -> (4, 2, 3, 4).
    """
    s_star = as_array(s_star, (4, 2, 3), "s_star")
    L = as_array(L, (4, 2, 3, 4), "L")
    return -(skew_of(s_star) @ L)


def stack(a: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Stack per-edge arrays over the 8 edges, leg-major then edge then component.

    (4, 2, 3) -> (24,) (errors), (4, 2, 3, 4) -> (24, 4) (interaction / error matrices);
    row 6 (i-1) + 3 (j-1) + k for leg i, edge j, component k. ``mask`` (4, 2) bool keeps only the
    valid edges (True), in the same order: -> (3 m,) or (3 m, 4) for m valid edges.
    """
    a = np.asarray(a, dtype=float)
    if a.shape not in ((4, 2, 3), (4, 2, 3, 4)):
        raise ValueError(f"a: expected shape (4, 2, 3) or (4, 2, 3, 4), got {a.shape}")
    tail = a.shape[3:]  # () for vectors, (4,) for matrices
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != (4, 2) or mask.dtype != bool:
            raise ValueError(f"mask: expected a (4, 2) bool array, got {mask.shape} {mask.dtype}")
        a = a[mask]  # (m, 3, ...) in leg-major, edge order
    return a.reshape((-1,) + tail)
