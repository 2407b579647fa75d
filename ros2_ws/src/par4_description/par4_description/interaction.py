"""Differential models and edge interaction matrices (seed eqs. 13-18, 19-22, 24-42, 43-46).

V = (xdot, ydot, zdot, omega_z) is the velocity of C4 in F_b (omega_z about z_e = z_b).
Vectors named ``*_b`` are in F_b, ``*_c`` in F_c; edge normals are in F_c (``n_c``) or pixels
(``n_p``). The geometry-side quantities (D_inv, G_i, M_i) are in F_b; the edge Jacobians map V
(F_b) to the time derivative of normals expressed in F_c or in pixels.

Stacking order (:func:`stack`): leg-major, then edge, then component: row 6 (i-1) + 3 (j-1) + k.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._arrays import as_array, cross
from .geometry import arm_frames, motor_points

if TYPE_CHECKING:
    from .params import Par4Params, RobotParams

__all__ = [
    "skew",
    "G_blocks",
    "D_inv",
    "M_matrices",
    "x_e_from_measurements",
    "edge_interaction_camera",
    "edge_interaction_pixel",
    "edge_error",
    "error_matrix_N",
    "stack",
]

_I3 = np.eye(3)
_EZ = np.array([0.0, 0.0, 1.0])


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices: (..., 3) -> (..., 3, 3), skew(a) @ b = a x b."""
    v = np.asarray(v, dtype=float)
    if v.ndim < 1 or v.shape[-1] != 3:
        raise ValueError(f"v: expected shape (..., 3), got {v.shape}")
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        (np.stack((z, -w, y), axis=-1), np.stack((w, z, -x), axis=-1), np.stack((-y, x, z), axis=-1)), axis=-2
    )


def G_blocks(robot: RobotParams, x_e: np.ndarray) -> np.ndarray:
    """Velocity of the ball-joint centres B_i: Bdot_i = G_i V, G_i = [I3 | -eps_i h x_e] (seed eqs. 10-12).

    x_e (3,) in F_b -> (4, 3, 4).
    """
    x_e = as_array(x_e, (3,), "x_e")
    G = np.zeros((4, 3, 4))
    G[:, :, :3] = _I3
    G[:, :, 3] = -(robot.eps * robot.nacelle_rod)[:, None] * x_e
    return G


def _check_u(u_b: np.ndarray) -> np.ndarray:
    return as_array(u_b, (4, 3), "u_b")


def D_inv(robot: RobotParams, q: np.ndarray, u_b: np.ndarray, x_e_b: np.ndarray) -> np.ndarray:
    """Differential inverse kinematic model qdot = D_inv V (seed eqs. 13-15).

    Row i: u_i^T G_i / (l y_pi^T u_i) = (u_i^T, -eps_i h u_i^T x_e) / (l y_pi^T u_i).
    q (4,), u_b (4, 3) unit leg directions in F_b, x_e_b (3,) in F_b -> (4, 4).
    Raises ValueError at a serial singularity of a leg (y_pi^T u_i = 0).
    """
    u = _check_u(u_b)
    x_e = as_array(x_e_b, (3,), "x_e_b")
    _, y_p, _ = arm_frames(robot, q)
    den = robot.arm_length * np.einsum("ij,ij->i", y_p, u)
    if not np.all(np.abs(den) > 1e-12):
        i = int(np.argmin(np.abs(den)))
        raise ValueError(f"leg {i + 1}: serial singularity (arm and forearm aligned, y_p.u = {den[i]:.3g})")
    out = np.empty((4, 4))
    out[:, :3] = u
    out[:, 3] = -(robot.eps * robot.nacelle_rod) * (u @ x_e)
    return out / den[:, None]


def M_matrices(robot: RobotParams, q: np.ndarray, u_b: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """Leg-direction Jacobians udot_i = M_i V in F_b (seed eqs. 16-18, the seed's (I3 - eps h x_e) is G_i).

    M_i = (1/L) (I3 - y_pi u_i^T / (y_pi^T u_i)) G_i. q (4,), u_b (4, 3), x_e (3,) in F_b -> (4, 3, 4).
    In F_c: cM_i = cRb M_i.
    """
    u = _check_u(u_b)
    _, y_p, _ = arm_frames(robot, q)
    G = G_blocks(robot, x_e)
    yu = np.einsum("ij,ij->i", y_p, u)
    proj = _I3 - y_p[:, :, None] * (u / yu[:, None])[:, None, :]  # (4, 3, 3)
    return np.einsum("iab,ibk->iak", proj, G) / robot.forearm_length


def x_e_from_measurements(
    robot: RobotParams, q: np.ndarray, u_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nacelle direction from the joints and the measured leg directions only (seed eqs. 19-22).

    B_i1 = A_i1(q) + L u_i, C4 = B_41 + (H/2) z_p4 - b_4, C1 = B_11 + (H/2) z_p1 - b_1,
    y_e = (C1 - C4) / |C1 - C4|, x_e = y_e x z_e. The FGM is never used.
    q (4,), u_b (4, 3) in F_b -> (x_e (3,), C4 (3,), C1 (3,)) in F_b.
    """
    u = _check_u(u_b)
    x_p, _, z_p = arm_frames(robot, q)
    half = 0.5 * robot.parallelogram_width
    A_i1 = motor_points(robot) + robot.arm_length * x_p - half * z_p
    B_i1 = A_i1 + robot.forearm_length * u  # seed eq. (21)-(22)
    C4 = B_i1[3] + half * z_p[3] - robot.b[3]  # seed eq. (19)
    C1 = B_i1[0] + half * z_p[0] - robot.b[0]  # seed eq. (20)
    d = C1 - C4
    y_e = d / np.linalg.norm(d)
    x_e = cross(y_e, _EZ)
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
    Q = -l w (y_pi^T n^j) / (A_i1^T w), R = -(I3 - w A_i1^T / (A_i1^T w)) u_i n^jT,
    cL_i^j = Q D_inv,i + R cRb M_i.
    q (4,), A_c (4, 3) points A_i1 in F_c, u_c (4, 3), n_c (4, 2, 3), x_e_b (3,) in F_b -> (4, 2, 3, 4).
    R is rank one: R M = -r (n^T M) with r = u - w (A.u) / (A.w), which is what is computed.
    """
    A_c = as_array(A_c, (4, 3), "A_c")
    u_c = as_array(u_c, (4, 3), "u_c")
    n_c = as_array(n_c, (4, 2, 3), "n_c")
    robot = params.robot
    cRb = params.camera.cRb
    u_b = u_c @ cRb  # bRc u_c, row-wise
    Dinv = D_inv(robot, q, u_b, x_e_b)  # (4, 4)
    M_c = np.einsum("ab,ibk->iak", cRb, M_matrices(robot, q, u_b, x_e_b))  # (4, 3, 4)
    _, y_b, _ = arm_frames(robot, q)
    y_c = y_b @ cRb.T
    w = cross(u_c[:, None, :], n_c)  # (4, 2, 3)
    Aw = np.einsum("ik,ijk->ij", A_c, w)
    yn = np.einsum("ik,ijk->ij", y_c, n_c)
    Q = (-robot.arm_length * yn / Aw)[..., None] * w  # (4, 2, 3)
    Au = np.einsum("ik,ik->i", A_c, u_c)
    r = u_c[:, None, :] - w * (Au[:, None] / Aw)[..., None]  # (4, 2, 3)
    nM = np.einsum("ijb,ibk->ijk", n_c, M_c)  # (4, 2, 4)
    return Q[..., None] * Dinv[:, None, None, :] - r[..., None] * nM[:, :, None, :]


def edge_interaction_pixel(params: Par4Params, cL: np.ndarray, n_c: np.ndarray) -> np.ndarray:
    """Pixel edge interaction matrices pL_i^j = pJ_c cL_i^j (seed eqs. 24-31).

    pJ_c = |K^T p_n| (I3 - p_n p_n^T) K^-T, p_n = K^-T c_n / |K^-T c_n| (and |K^T p_n| = 1 / |K^-T c_n|).
    cL (4, 2, 3, 4), n_c (4, 2, 3) -> (4, 2, 3, 4).
    """
    cL = as_array(cL, (4, 2, 3, 4), "cL")
    n_c = as_array(n_c, (4, 2, 3), "n_c")
    Kinv = params.camera.K_inv
    raw = n_c @ Kinv  # row-wise K^-T n
    norm = np.sqrt(np.einsum("ijk,ijk->ij", raw, raw))
    p = raw / norm[..., None]
    KL = np.einsum("ba,ijbk->ijak", Kinv, cL)  # K^-T cL
    pKL = np.einsum("ija,ijak->ijk", p, KL)
    return (KL - p[..., None] * pKL[:, :, None, :]) / norm[..., None, None]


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
    # -(s* x L[:, :, :, k]) for each column k
    return -cross(s_star[:, :, None, :], np.swapaxes(L, -1, -2)).swapaxes(-1, -2)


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
