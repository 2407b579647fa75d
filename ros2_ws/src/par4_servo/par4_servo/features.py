"""Measured edges -> checked features, leg geometry and interaction matrices (seed eqs. 19-22, 24-42).

Everything here calls the model library (:mod:`par4_description`); nothing re-derives it. Shapes
follow LegEdges: per-edge arrays are (4, 2, ...) [leg, edge], leg-major. Edge normals of edges
marked invalid are ignored (they may be zeros); every computation touching them is masked out.

The leg geometry comes from the measurements only (:mod:`par4_description.measured`, whose plain
references are ``leg_direction_from_edges``, ``x_e_from_measurements`` and ``leg_ends``): u_i from
the two edges of leg i, x_e, C4 and C1 from q and u_1, u_4 (seed eqs. 19-22), and the axis points
A_i1 from q. The forward geometric model is never called. A leg with a missing edge gets the
direction its ball joint implies given the measured nacelle; legs 1 and 4 cannot be missing (they
give x_e). Every function here serves every cycle, all 8 edges or fewer, and the goals.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from par4_description.interaction import edge_interaction_camera_dinv, edge_interaction_pixel_dinv
from par4_description.measured import ArmTerms, arm_terms, measured_legs
from par4_description.params import Par4Params

from .status import Reason

__all__ = ["EdgeInput", "LegGeometry", "Interaction", "check_edges", "check_joints", "leg_geometry", "interaction",
           "interaction_matrices"]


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
    The first refused edge (leg-major) is named, unit normals before the spaces.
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
    # Per edge, the quadratic forms of z = (c_n, p_n): c.c, p.p, c.(K^T p), |K^T p|^2, in two matmuls;
    # |n|^2 - 1 = (|n| - 1)(|n| + 1) is compared with 2 tol (first order, exact enough for a tolerance),
    # |c_n - K^T p / |K^T p||^2 = 2 - 2 c.(K^T p) / |K^T p| for unit c_n with tol^2. Any NaN or inf,
    # valid edge or not, makes the sum of the c.c and p.p non-finite (unit-scale normals cannot overflow).
    z = np.concatenate((a_c, a_p), axis=-1).reshape(8, 6)
    forms = (((z @ _edge_forms(params)).reshape(8, 4, 6) * z[:, None, :]) @ _ONES6).tolist()
    used = ok.reshape(8).tolist()
    tu, ts2 = 2.0 * unit_tolerance, spaces_tolerance * spaces_tolerance
    total, refused = 0.0, False
    for (cc, pp, cb, bb), u in zip(forms, used, strict=True):  # NaN fails every comparison
        total += cc + pp
        if u and not (abs(cc - 1.0) <= tu and abs(pp - 1.0) <= tu and bb > 0.0
                      and 2.0 - 2.0 * cb / math.sqrt(bb) <= ts2):
            refused = True
    if refused or not math.isfinite(total):
        return (None, *_refusal(forms, used, tu, ts2, math.isfinite(total)))
    return EdgeInput(a_c, a_p, ok), Reason.NONE, ""


def _refusal(forms: list, used: list, tu: float, ts2: float, finite: bool) -> tuple[Reason, str]:
    """Why :func:`check_edges` refuses: NaN / inf anywhere, else the first edge (leg-major) with a
    non-unit normal, else the first whose two spaces disagree."""
    if not finite:
        return Reason.NON_FINITE_INPUT, "edge normals"
    for k, ((cc, pp, _, _), u) in enumerate(zip(forms, used, strict=True)):
        if u and not (abs(cc - 1.0) <= tu and abs(pp - 1.0) <= tu):
            return Reason.NON_UNIT_NORMAL, (
                f"leg {k // 2 + 1} edge {k % 2 + 1}: |c_n| = {math.sqrt(cc):.9g}, |p_n| = {math.sqrt(pp):.9g}")
    k = next(k for k, ((_, _, cb, bb), u) in enumerate(zip(forms, used, strict=True))
             if u and not (bb > 0.0 and 2.0 - 2.0 * cb / math.sqrt(bb) <= ts2))
    _, _, cb, bb = forms[k]
    gap = math.sqrt(max(2.0 - 2.0 * cb / math.sqrt(bb), 0.0)) if bb > 0.0 else math.inf
    return Reason.SPACES_DISAGREE, f"leg {k // 2 + 1} edge {k % 2 + 1}: |c_n - K^T p_n / |K^T p_n|| = {gap:.3g}"


_ONES6 = np.ones(6)


@functools.lru_cache(maxsize=16)
def _edge_forms(params: Par4Params) -> np.ndarray:
    """(6, 24): the four quadratic forms of z = (c_n, p_n) of :func:`check_edges`, side by side."""
    K = params.camera.K
    Q = np.zeros((4, 6, 6))
    Q[0, :3, :3] = np.eye(3)
    Q[1, 3:, 3:] = np.eye(3)
    Q[2, :3, 3:] = 0.5 * K.T
    Q[2, 3:, :3] = 0.5 * K
    Q[3, 3:, 3:] = K @ K.T
    return np.ascontiguousarray(Q.transpose(1, 0, 2).reshape(6, 24))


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


class LegGeometry(NamedTuple):
    """Leg geometry from the joints and the edges (measurements only).

    q (4,); u_c, u_b (4, 3) leg directions in F_c, F_b (measured, or implied for a leg with a lost
    edge, see ``measured``); A_c (4, 3) axis points A_i1 in F_c; x_e (3,), C4 (3,), C1 (3,) in F_b
    (seed eqs. 19-22); y_b (4, 3) the arms' y_pi in F_b; measured (4,) bool: u_i from the two edges;
    closure_error [m]: max_i |A_i1 B_i1(q, X_meas) - L u_i| (legs with a lost edge: ||A_i1 B_i1| - L|).
    """

    q: np.ndarray
    u_c: np.ndarray
    u_b: np.ndarray
    A_c: np.ndarray
    x_e: np.ndarray
    C4: np.ndarray
    C1: np.ndarray
    y_b: np.ndarray
    measured: np.ndarray
    closure_error: float

    @property
    def X_meas(self) -> np.ndarray:
        """(4,) the measured pose (C4, theta = atan2(x_e))."""
        C4, x_e = self.C4, self.x_e
        return np.array([C4[0], C4[1], C4[2], math.atan2(x_e[1], x_e[0])])


def leg_geometry(params: Par4Params, q: np.ndarray, n_c: np.ndarray, valid: np.ndarray,
                 arms: ArmTerms | None = None, all_valid: bool | None = None) -> tuple[LegGeometry | None, Reason, str]:
    """The leg geometry of a checked measurement: -> (LegGeometry or None, reason, detail).

    :func:`par4_description.measured.measured_legs` (seed eqs. 6, 19-22); ``arms``: its
    :func:`~par4_description.measured.arm_terms` at q, ``all_valid``: valid.all(), if the caller has
    them. None with NACELLE_UNMEASURED when an edge of leg 1 or 4 is missing, MODEL_ERROR when the
    model cannot be evaluated (degenerate directions).
    """
    arms = arm_terms(params, q) if arms is None else arms
    if valid.all() if all_valid is None else all_valid:
        legs = measured_legs(params, arms, n_c)
    else:
        both = valid[:, 0] & valid[:, 1]
        if not (both[0] and both[3]):
            missing = [str(i + 1) for i in (0, 3) if not both[i]]
            return None, Reason.NACELLE_UNMEASURED, f"leg {', '.join(missing)} lost"
        legs = measured_legs(params, arms, n_c, both)
    closure = legs.worst_closure
    if closure != closure:  # NaN: a direction or x_e could not be evaluated
        if not np.isfinite(legs.u_c[legs.measured]).all():
            return None, Reason.MODEL_ERROR, "leg direction from parallel edges"
        if not np.isfinite(legs.x_e).all():
            return None, Reason.MODEL_ERROR, "x_e: C1 and C4 coincide"
        return None, Reason.MODEL_ERROR, "leg direction implied by the nacelle"
    geom = LegGeometry(q, legs.u_c, legs.u_b, arms.A_c, legs.x_e, legs.C4, legs.C1, arms.y_b, legs.measured, closure)
    return geom, Reason.NONE, ""


class Interaction(NamedTuple):
    """L (4, 2, 3, 4) in the feature space, cL (seed eq. 42) or pL (eq. 31), and D_inv (4, 4) (eq. 13)."""

    L: np.ndarray
    D_inv: np.ndarray


def interaction(params: Par4Params, geom: LegGeometry, n_c: np.ndarray, valid: np.ndarray, space: str,
                all_valid: bool | None = None) -> Interaction:
    """Edge interaction matrices in the feature space and D_inv at the measured geometry, in one pass
    (:func:`par4_description.interaction.edge_interaction_camera_dinv` / ``_pixel_dinv``).

    Rows of edges not in ``valid`` are zero (their normals are not used). ``all_valid``: valid.all()
    if the caller knows it. Raises ValueError at a serial singularity of a leg.
    """
    fused = edge_interaction_pixel_dinv if space == "pixel" else edge_interaction_camera_dinv
    if valid.all() if all_valid is None else all_valid:
        return Interaction(*fused(params, geom.q, geom.A_c, geom.u_c, n_c, geom.x_e, geom.y_b, geom.u_b))
    n = np.where(valid[..., None], n_c, _SAFE_PAIR)
    with np.errstate(divide="ignore", invalid="ignore"):  # rows of masked edges may divide by 0
        L, Dinv = fused(params, geom.q, geom.A_c, geom.u_c, n, geom.x_e, geom.y_b, geom.u_b)
    return Interaction(np.where(valid[..., None, None], L, 0.0), Dinv)


def interaction_matrices(params: Par4Params, geom: LegGeometry, n_c: np.ndarray, valid: np.ndarray,
                         space: str, all_valid: bool | None = None) -> np.ndarray:
    """The L of :func:`interaction`: (4, 2, 3, 4), zero rows for the edges not in ``valid``."""
    return interaction(params, geom, n_c, valid, space, all_valid).L


# Placeholder unit normals for masked edges (two orthogonal ones per leg: u = -z); rows discarded.
_SAFE_PAIR = np.broadcast_to(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), (4, 2, 3))
