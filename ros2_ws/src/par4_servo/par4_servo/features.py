"""Measured edges -> checked features, leg geometry and interaction matrices (seed eqs. 19-22, 24-42).

Everything here calls the model library (:mod:`par4_description`); nothing re-derives it. Shapes
follow LegEdges: per-edge arrays are (4, 2, ...) [leg, edge], leg-major. Edge normals of edges
marked invalid are ignored (they may be zeros); every computation touching them is masked out.

The leg geometry comes from the measurements only: u_i from the two edges of leg i
(``leg_direction_from_edges``), x_e, C4 and C1 from q and u_1, u_4 (seed eqs. 19-22,
``x_e_from_measurements``), and the axis points A_i1 from q. The forward geometric model is never
called. A leg with a missing edge gets the direction its ball joint implies given the measured
nacelle (``leg_ends(q, X_meas)``); legs 1 and 4 cannot be missing (they give x_e).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from par4_description.geometry import leg_ends
from par4_description.interaction import edge_interaction_camera, edge_interaction_pixel, x_e_from_measurements
from par4_description.interaction import skew as _skew
from par4_description.lines import leg_direction_from_edges
from par4_description.params import Par4Params

from .status import Reason

__all__ = ["EdgeInput", "LegGeometry", "check_edges", "check_joints", "leg_geometry", "interaction_matrices",
           "FastConstants", "check_edges_all", "leg_geometry_all"]


@dataclass(frozen=True, eq=False)
class EdgeInput:
    """One LegEdges message as arrays: n_c (4, 2, 3) camera normals, n_p (4, 2, 3) pixel normals,
    valid (4, 2) bool. Built with :func:`check_edges`."""

    n_c: np.ndarray
    n_p: np.ndarray
    valid: np.ndarray

    def normals(self, space: str) -> np.ndarray:
        """The normals in the feature space "camera" or "pixel"."""
        return self.n_c if space == "camera" else self.n_p


def check_edges(
    params: Par4Params,
    n_c: object,
    n_p: object,
    valid: object,
    unit_tolerance: float = 1e-6,
    spaces_tolerance: float = 1e-6,
) -> tuple[EdgeInput | None, Reason, str]:
    """Validate raw edge arrays: -> (EdgeInput or None, reason, detail).

    Refused (None): wrong shapes (MALFORMED_EDGES), any NaN/inf, valid or not (NON_FINITE_INPUT),
    a valid normal with |1 - |n|| > unit_tolerance in either space (NON_UNIT_NORMAL), a valid edge
    whose camera normal is not K^T p_n / |K^T p_n| within spaces_tolerance (SPACES_DISAGREE, seed eq. 2).
    """
    try:
        a_c = np.asarray(n_c, dtype=float)
        a_p = np.asarray(n_p, dtype=float)
        ok = np.asarray(valid)
    except (TypeError, ValueError) as exc:
        return None, Reason.MALFORMED_EDGES, str(exc)
    if a_c.shape != (4, 2, 3) or a_p.shape != (4, 2, 3) or ok.shape != (4, 2):
        return None, Reason.MALFORMED_EDGES, f"shapes {a_c.shape}, {a_p.shape}, {ok.shape}"
    ok = ok.astype(bool)
    # Any NaN or inf makes the sum non-finite (unit-scale normals cannot overflow).
    if not math.isfinite(float(a_c.sum() + a_p.sum())):
        return None, Reason.NON_FINITE_INPUT, "edge normals"
    sq_c = (a_c * a_c).sum(axis=-1)
    sq_p = (a_p * a_p).sum(axis=-1)
    # |n|^2 - 1 = (|n| - 1)(|n| + 1): compare with 2 tol (first order), exact enough for a tolerance.
    dev = np.maximum(np.abs(sq_c - 1.0), np.abs(sq_p - 1.0))
    bad = ok & (dev > 2.0 * unit_tolerance)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        return None, Reason.NON_UNIT_NORMAL, (
            f"leg {i + 1} edge {j + 1}: |c_n| = {np.sqrt(sq_c[i, j]):.9g}, |p_n| = {np.sqrt(sq_p[i, j]):.9g}"
        )
    back = a_p @ params.camera.K  # row-wise K^T p_n, parallel to c_n (same sign) when consistent
    # |c_n - back/|back||^2 = 2 - 2 c_n.back/|back| for unit c_n (invalid edges: 1 added to |back|^2
    # only to keep the division finite; they are not looked at).
    gap2 = 2.0 - 2.0 * (a_c * back).sum(axis=-1) / np.sqrt((back * back).sum(axis=-1) + ~ok)
    bad = ok & (gap2 > spaces_tolerance * spaces_tolerance)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        gap = math.sqrt(max(float(gap2[i, j]), 0.0))
        return None, Reason.SPACES_DISAGREE, f"leg {i + 1} edge {j + 1}: |c_n - K^T p_n / |K^T p_n|| = {gap:.3g}"
    return EdgeInput(a_c, a_p, ok), Reason.NONE, ""


def check_joints(q: object) -> tuple[np.ndarray | None, Reason, str]:
    """Joint positions (4,) [rad], finite: -> (q or None, reason, detail)."""
    try:
        a = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        return None, Reason.MALFORMED_JOINTS, str(exc)
    if a.shape != (4,):
        return None, Reason.MALFORMED_JOINTS, f"shape {a.shape}"
    if not math.isfinite(float(a.sum())):
        return None, Reason.NON_FINITE_INPUT, f"joint positions {a.tolist()}"
    return a, Reason.NONE, ""


@dataclass(frozen=True, eq=False)
class LegGeometry:
    """Leg geometry from the joints and the edges (measurements only).

    q (4,); u_c, u_b (4, 3) leg directions in F_c, F_b (measured, or implied for a leg with a lost
    edge, see ``measured``); A_c (4, 3) axis points A_i1 in F_c; x_e (3,), C4 (3,), C1 (3,) in F_b
    (seed eqs. 19-22); X_meas (4,) = (C4, theta = atan2(x_e));
    measured (4,) bool: u_i from the two edges; closure_error [m]: max_i |A_i1 B_i1(q, X_meas) - L u_i|
    (legs with a lost edge: ||A_i1 B_i1| - L|).
    """

    q: np.ndarray
    u_c: np.ndarray
    u_b: np.ndarray
    A_c: np.ndarray
    x_e: np.ndarray
    C4: np.ndarray
    C1: np.ndarray
    X_meas: np.ndarray
    measured: np.ndarray
    closure_error: float


def leg_geometry(params: Par4Params, q: np.ndarray, n_c: np.ndarray, valid: np.ndarray) -> tuple[
    LegGeometry | None, Reason, str
]:
    """The leg geometry of a checked measurement: -> (LegGeometry or None, reason, detail).

    None with NACELLE_UNMEASURED when an edge of leg 1 or 4 is missing, MODEL_ERROR when the model
    cannot be evaluated (degenerate directions).
    """
    robot = params.robot
    both = valid[:, 0] & valid[:, 1]
    if not (both[0] and both[3]):
        missing = [str(i + 1) for i in (0, 3) if not both[i]]
        return None, Reason.NACELLE_UNMEASURED, f"leg {', '.join(missing)} lost"
    all_legs = bool(valid.all())
    u_c = leg_direction_from_edges(n_c if all_legs else np.where(both[:, None, None], n_c, _SAFE_PAIR))
    if not math.isfinite(float(u_c.sum())):
        return None, Reason.MODEL_ERROR, "leg direction from parallel edges"
    cRb = params.camera.cRb
    u_b = u_c @ cRb  # bRc u_c, row-wise
    x_e, C4, C1 = x_e_from_measurements(robot, q, u_b)
    if not math.isfinite(float(x_e.sum())):
        return None, Reason.MODEL_ERROR, "x_e: C1 and C4 coincide"
    X_meas = np.array([C4[0], C4[1], C4[2], math.atan2(x_e[1], x_e[0])])
    A, B = leg_ends(robot, q, X_meas)  # (4, 2, 3) in F_b; B from the measured nacelle
    d = B[:, 0] - A[:, 0]  # A_i1 B_i1 implied by the joints and the measured nacelle
    A_c = A[:, 0] @ cRb.T + params.camera.ctb
    # Closure of each chain (seed eq. 6): |A_i1 B_i1 - L u_i| [m], the ball-joint mismatch; it also
    # holds ||C1 - C4| - h| (leg 1) and is 0 for leg 4 (which gives C4). A leg with a lost edge has
    # no u_i: its length mismatch ||A_i1 B_i1| - L| only, and the implied direction replaces u_i.
    fore = robot.forearm_lengths[:, None]  # L_i
    if all_legs:
        r = d - fore * u_b
        closure = math.sqrt(float((r * r).sum(axis=1).max()))
    else:
        length = np.sqrt((d * d).sum(axis=1))
        r = d - fore * u_b
        mismatch = np.where(both, np.sqrt((r * r).sum(axis=1)), np.abs(length - robot.forearm_lengths))
        closure = float(mismatch.max())
        u_b = np.where(both[:, None], u_b, d / length[:, None])
        u_c = u_b @ cRb.T
    geom = LegGeometry(q=q, u_c=u_c, u_b=u_b, A_c=A_c, x_e=x_e, C4=C4, C1=C1, X_meas=X_meas,
                       measured=both, closure_error=closure)
    return geom, Reason.NONE, ""


def interaction_matrices(params: Par4Params, geom: LegGeometry, n_c: np.ndarray, valid: np.ndarray,
                         space: str, all_valid: bool | None = None) -> np.ndarray:
    """Edge interaction matrices in the feature space: (4, 2, 3, 4), cL (seed eq. 42) or pL (eq. 31).

    Rows of edges not in ``valid`` are zero (their normals are not used). ``all_valid``: valid.all()
    if the caller knows it.
    """
    if valid.all() if all_valid is None else all_valid:
        L = edge_interaction_camera(params, geom.q, geom.A_c, geom.u_c, n_c, geom.x_e)
        return edge_interaction_pixel(params, L, n_c) if space == "pixel" else L
    n = np.where(valid[..., None], n_c, _SAFE_PAIR)
    with np.errstate(divide="ignore", invalid="ignore"):  # rows of masked edges may divide by 0
        L = edge_interaction_camera(params, geom.q, geom.A_c, geom.u_c, n, geom.x_e)
        if space == "pixel":
            L = edge_interaction_pixel(params, L, n)
    return np.where(valid[..., None, None], L, 0.0)


# Placeholder unit normals for masked edges (two orthogonal ones per leg: u = -z); rows discarded.
_SAFE_PAIR = np.broadcast_to(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), (4, 2, 3))


# ---------------------------------------------------------------------------------------------
# Fast path for the nominal cycle (all 8 edges valid): the same checks and the same leg geometry
# as check_edges / leg_geometry, with the per-edge work batched in a few matmuls.

_ONES3 = np.ones(3)
_ONES6 = np.ones(6)
_ALL_EDGES = np.ones((4, 2), dtype=bool)


class FastConstants:
    """Per-parameters constants of :func:`check_edges_all` and :func:`leg_geometry_all`."""

    def __init__(self, params: Par4Params) -> None:
        robot, cam = params.robot, params.camera
        self.params = params
        K = cam.K
        # Quadratic forms of z = (c_n, p_n) (6,): c.c, p.p, c.(K^T p), |K^T p|^2 (check_edges).
        Q = np.zeros((4, 6, 6))
        Q[0, :3, :3] = np.eye(3)
        Q[1, 3:, 3:] = np.eye(3)
        Q[2, :3, 3:] = 0.5 * K.T
        Q[2, 3:, :3] = 0.5 * K
        Q[3, 3:, 3:] = K @ K.T
        self.quad = np.ascontiguousarray(Q.transpose(1, 0, 2).reshape(6, 24))
        # [cos q_i, sin q_i] @ arm_basis[i] = (l_i x_pi, y_pi, l_i cRb x_pi) (seed Sec. II, eq. 5).
        rad, mz = robot.radial, np.array([0.0, 0.0, -1.0])
        basis = np.zeros((4, 2, 9))
        basis[:, 0, 0:3], basis[:, 1, 0:3] = rad, mz  # x_p = cos q rad + sin q (-z)
        basis[:, 0, 3:6], basis[:, 1, 3:6] = mz, -rad  # y_p = cos q (-z) - sin q rad
        basis[:, :, 0:3] *= robot.arm_lengths[:, None, None]
        basis[:, :, 6:9] = basis[:, :, 0:3] @ cam.cRb.T
        self.arm_basis = basis
        # A_i1 = P_i - (H_i/2) z_pi + l_i x_pi, in F_c: A0_c + l_i cRb x_pi.
        self.A0_c = (robot.P - (0.5 * robot.parallelogram_widths)[:, None] * robot.z_p) @ cam.cRb.T + cam.ctb
        self.fore_b = robot.forearm_lengths[:, None].copy()  # L_i
        self.P_minus_b = robot.P - robot.b
        self.eps_h_list = robot.eps_h.tolist()


def check_edges_all(
    const: FastConstants, n_c: object, n_p: object, valid: object, unit_tolerance: float = 1e-6,
    spaces_tolerance: float = 1e-6,
) -> EdgeInput | None:
    """:func:`check_edges` for the nominal case: an EdgeInput when all 8 edges are valid and pass
    every check of check_edges (unit normals, c_n = K^T p_n / |K^T p_n| (seed eq. 2), same tolerances
    and formulas up to rounding), else None (then call check_edges for the reason). The four
    quadratic forms of each edge's z = (c_n, p_n) come from two matmuls; a NaN or inf anywhere makes
    one of them non-finite, which fails the comparisons: None."""
    try:
        a_c = np.asarray(n_c, dtype=float)
        a_p = np.asarray(n_p, dtype=float)
        ok = np.asarray(valid)
    except (TypeError, ValueError):
        return None
    if a_c.shape != (4, 2, 3) or a_p.shape != (4, 2, 3) or ok.shape != (4, 2) or not ok.all():
        return None
    z = np.concatenate((a_c, a_p), axis=-1).reshape(8, 6)
    F = ((z @ const.quad).reshape(8, 4, 6) * z[:, None, :]) @ _ONES6  # (8, 4) c.c, p.p, c.K^T p, |K^T p|^2
    tu, ts2 = 2.0 * unit_tolerance, spaces_tolerance * spaces_tolerance
    for cc, pp, cb, bb in F.tolist():  # NaN fails every comparison
        if not (abs(cc - 1.0) <= tu and abs(pp - 1.0) <= tu and bb > 0.0 and 2.0 - 2.0 * cb / math.sqrt(bb) <= ts2):
            return None
    return EdgeInput(a_c, a_p, _ALL_EDGES.copy())


def leg_geometry_all(const: FastConstants, q: np.ndarray, n_c: np.ndarray) -> tuple | None:
    """The leg geometry of :func:`leg_geometry` when all 8 edges are valid (seed eqs. 6, 19-22).

    u_i = -(n^1 x n^2) / |n^1 x n^2| (the labels of seed eq. 3), x_e and C4 from legs 1 and 4, A_i1
    from q (eq. 5); the closure of chain i (eq. 6) is |C4 + eps_i h y_e - (P_i + l x_pi + L u_i - b_i)|
    (= |B_i1 - A_i1 - L u_i|: the parallelogram offsets cancel).
    -> (u_c, u_b, A_c, x_e, y_b, closure_error) with y_b (4, 3) the arms' y_pi in F_b (for D_inv),
    or None when the model cannot be evaluated (then call leg_geometry for the reason).
    """
    params = const.params
    m = (_skew(n_c[:, 1]) @ n_c[:, 0, :, None])[..., 0]  # n^2 x n^1 = -(n^1 x n^2), exactly
    u_c = m / np.sqrt((m * m) @ _ONES3)[:, None]
    u_b = u_c @ params.camera.cRb
    cs = np.empty((4, 1, 2))
    np.cos(q, out=cs[:, 0, 0])
    np.sin(q, out=cs[:, 0, 1])
    xy = (cs @ const.arm_basis)[:, 0]  # (4, 9): l x_p, y_p, l cRb x_p
    B = (const.P_minus_b + xy[:, 0:3] + const.fore_b * u_b).tolist()  # C1 row 0, C4 row 3
    c1x, c1y, _ = B[0]
    c4x, c4y, c4z = B[3]
    d0, d1 = c1x - c4x, c1y - c4y
    h = math.sqrt(d1 * d1 + d0 * d0)
    if not (math.isfinite(h) and h > 0.0):
        return None
    ex, ey = d1 / h, -d0 / h
    worst = total = 0.0
    for (bx, by, bz), eh in zip(B, const.eps_h_list, strict=True):  # r = C4 + eps h y_e - B, y_e = (-ey, ex, 0)
        rx, ry, rz = c4x - eh * ey - bx, c4y + eh * ex - by, c4z - bz
        v = rx * rx + ry * ry + rz * rz
        total += v
        if v > worst:
            worst = v
    if not math.isfinite(total):  # parallel edges (u not finite) or a degenerate model
        return None
    closure = math.sqrt(worst)
    return u_c, u_b, const.A0_c + xy[:, 6:9], np.array([ex, ey, 0.0]), xy[:, 3:6], closure
