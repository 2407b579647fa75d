"""Desired edges s* (seed Sec. IV-D): from a desired pose, from recorded edges, or captured.

A :class:`Goal` holds s* in both feature spaces, which edges it has, the joint positions q* of the
desired configuration (known, estimated from the edges, or None) and, when q* is known, the
interaction matrices at the desired features (for ``interaction: desired | mean``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from par4_description.geometry import UnreachablePoseError, igm
from par4_description.lines import leg_axes, model_edges
from par4_description.params import Par4Params

from .checks import axis_points_camera, edges_off_side, goal_joints_problem, goal_pose_problem
from .edge_noise import edge_normal_sigma
from .features import EdgeInput, LegGeometry, check_edges, check_joints, interaction_matrices, leg_geometry
from .status import Reason

__all__ = ["Goal", "GoalError", "goal_from_pose", "goal_from_edges", "joints_from_edges", "rough_legs"]


class GoalError(ValueError):
    """A goal that cannot be used; ``reason`` is a :class:`Reason`."""

    def __init__(self, reason: Reason, message: str) -> None:
        self.reason = reason
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Goal:
    """Desired edges. edges: EdgeInput (s* in both spaces and its valid mask); q: (4,) joints of the
    desired configuration or None; q_estimated: q came from :func:`joints_from_edges`; pose: (4,) the
    desired pose when the goal was given as one (display only, never used by the law); geometry and
    L_camera / L_pixel (4, 2, 3, 4): the desired leg geometry and interaction matrices (None without q);
    source: where it came from ("pose", "edges", "capture", a file name...)."""

    edges: EdgeInput
    q: np.ndarray | None
    q_estimated: bool
    pose: np.ndarray | None
    geometry: LegGeometry | None
    L_camera: np.ndarray | None
    L_pixel: np.ndarray | None
    source: str
    left_out: str = ""

    def s_star(self, space: str) -> np.ndarray:
        return self.edges.normals(space)

    def L_star(self, space: str) -> np.ndarray | None:
        return self.L_camera if space == "camera" else self.L_pixel


def _desired_interaction(params: Par4Params, edges: EdgeInput, q: np.ndarray):
    geom, reason, detail = leg_geometry(params, q, edges.n_c, edges.valid)
    if geom is None:
        return None, None, None, f"{reason.name}: {detail}"
    Lc = interaction_matrices(params, geom, edges.n_c, edges.valid, "camera")
    Lp = interaction_matrices(params, geom, edges.n_c, edges.valid, "pixel")
    if not (np.isfinite(Lc).all() and np.isfinite(Lp).all()):
        return None, None, None, "interaction matrices not finite at the goal"
    return geom, Lc, Lp, ""


def goal_from_pose(params: Par4Params, X: object, source: str = "pose") -> Goal:
    """Goal from a desired pose X = (x, y, z [m], theta [rad]) of C4: s* = the model's edges at
    (igm(X), X) (seed eqs. 1-5). Raises GoalError (INVALID_GOAL) if unreachable, degenerate or not
    fully visible."""
    Xa = np.asarray(X, dtype=float)
    if Xa.shape != (4,) or not np.isfinite(Xa).all():
        raise GoalError(Reason.INVALID_GOAL, f"goal pose must be 4 finite numbers, got {X!r}")
    why = goal_pose_problem(params, Xa)
    if why is not None:
        raise GoalError(Reason.INVALID_GOAL, f"goal pose {_pose_text(Xa)}: {why}")
    try:
        q = igm(params.robot, Xa)
        me = model_edges(params, q, Xa)
    except (UnreachablePoseError, ValueError) as exc:
        raise GoalError(Reason.INVALID_GOAL, f"goal pose {_pose_text(Xa)}: {exc}") from None
    if not me.visible.all():
        legs = ", ".join(str(i + 1) for i in np.flatnonzero(~me.visible))
        raise GoalError(Reason.INVALID_GOAL, f"goal pose {_pose_text(Xa)}: leg {legs} not fully in the image")
    edges = EdgeInput(me.n_c, me.n_p, np.ones((4, 2), dtype=bool))
    geom, Lc, Lp, why = _desired_interaction(params, edges, q)
    if geom is None:
        raise GoalError(Reason.INVALID_GOAL, f"goal pose {_pose_text(Xa)}: {why}")
    return Goal(edges, q, False, Xa.copy(), geom, Lc, Lp, source)


def goal_from_edges(
    params: Par4Params,
    n_c: object,
    n_p: object,
    valid: object,
    q: object | None = None,
    source: str = "edges",
    unit_tolerance: float = 1e-6,
    spaces_tolerance: float = 1e-6,
    max_closure: float = 0.03,
    residual: object | None = None,
    num_samples: object | None = None,
    max_spread_ratio: float = 0.0,
    span: float = 0.8,
) -> Goal:
    """Goal from recorded or captured edges ("teach by showing"), with the joints of that
    configuration when known (q None: estimated by :func:`joints_from_edges`, which needs all 8
    edges; without q* the desired interaction is unknown). Raises GoalError for edges that fail the
    checks of :func:`par4_servo.features.check_edges`, with fewer than 2 valid edges, or whose leg
    directions do not close the chains with the given joints (closure error > ``max_closure`` [m]).

    With the edges' fit residuals and sample counts (LegEdges) and ``max_spread_ratio`` > 0, a leg 2
    or 3 with an edge whose fit explains a normal error over ``max_spread_ratio`` times the median
    edge's is left out of s* (:func:`rough_legs`; ``span`` as the servo's ``edge_sample_span``)."""
    edges, reason, detail = check_edges(params, n_c, n_p, valid, unit_tolerance, spaces_tolerance)
    if edges is None:
        raise GoalError(Reason.INVALID_GOAL, f"goal edges refused ({reason.name}): {detail}")
    if edges.valid.sum() < 2:
        raise GoalError(Reason.INVALID_GOAL, f"goal has {int(edges.valid.sum())} valid edges (N needs rank 4)")
    estimated = q is None
    if q is None:
        qa = joints_from_edges(params, edges)
    else:
        qa, reason, detail = check_joints(q)
        if qa is None:
            raise GoalError(Reason.INVALID_GOAL, f"goal joints refused ({reason.name}): {detail}")
    geom = Lc = Lp = None
    if qa is not None and (why := goal_joints_problem(params, qa)) is not None:
        raise GoalError(Reason.INVALID_GOAL, f"goal joints: {why}")
    left_out = ""
    if max_spread_ratio > 0.0 and residual is not None and num_samples is not None and qa is not None:
        drop, left_out = rough_legs(params, edges, qa, residual, num_samples, max_spread_ratio, span)
        if drop.any():
            keep = edges.valid & ~drop[:, None]
            edges = EdgeInput(np.where(keep[..., None], edges.n_c, 0.0), np.where(keep[..., None], edges.n_p, 0.0),
                              keep)
    if qa is not None:
        off = edges_off_side(axis_points_camera(params, qa), edges.n_c, edges.valid, params.robot.leg_radius)
        if off.any():
            which = ", ".join(f"leg {i + 1} edge {j + 1}" for i, j in np.argwhere(off))
            raise GoalError(Reason.INVALID_GOAL, f"goal edges on the wrong side of their legs given the goal joints "
                            f"(A_i1 . n != -R): {which}")
        geom, Lc, Lp, _ = _desired_interaction(params, edges, qa)
        if geom is not None and geom.closure_error > max_closure:
            raise GoalError(Reason.INVALID_GOAL, f"goal edges inconsistent with the goal joints (closure error "
                            f"{geom.closure_error * 1e3:.1f} mm > {max_closure * 1e3:.1f} mm)")
    return Goal(edges, qa, estimated and qa is not None, None, geom, Lc, Lp, source, left_out)


# Legs that may be left out of s*: x_e needs legs 1 and 4 (seed eqs. 19-22), whose direction then
# implies the others'.
OPTIONAL_LEGS = (1, 2)  # 0-based: legs 2 and 3


def rough_legs(params: Par4Params, edges: EdgeInput, q: np.ndarray, residual: object, num_samples: object,
               max_ratio: float, span: float = 0.8) -> tuple[np.ndarray, str]:
    """Legs 2 and 3 whose goal edges are not reliable: -> ((4,) bool, why).

    The tracker's line of a leg seen short or nearly end-on can be off by a sub-pixel amount that
    depends on how the tracker came there (a bias that does not cancel between s and s*: the servo
    then balances e away from the goal). Such an edge shows it in its own fit: the normal error its
    residuals and extent explain (:func:`par4_servo.edge_noise.edge_normal_sigma`) is far above the
    other edges' of the same image. A leg 2 or 3 with an edge over ``max_ratio`` times the median of
    the valid edges is flagged, both edges (a lone edge's side check allows R, not R / 2, and refuses
    the lone edge of a leg the model predicts a few mm off).
    Nothing is flagged when the residuals are unknown or the leg geometry cannot be computed.
    """
    drop = np.zeros(4, dtype=bool)
    try:
        r = np.asarray(residual, dtype=float).reshape(4, 2)
        n = np.asarray(num_samples, dtype=float).reshape(4, 2)
    except (TypeError, ValueError):
        return drop, ""
    sigma = edge_normal_sigma(params, q, edges.n_c, edges.n_p, edges.valid, r, n, span)
    if sigma is None:
        return drop, ""
    known = edges.valid & (sigma > 0.0)
    if known.sum() < 3:
        return drop, ""
    ratio = sigma / float(np.median(sigma[known]))
    why = []
    for i in OPTIONAL_LEGS:
        if known[i].any() and float(ratio[i][known[i]].max()) > max_ratio:
            drop[i] = True
            why.append(f"leg {i + 1} (edge fit {float(ratio[i][known[i]].max()):.0f} x the median edge's)")
    return drop, "; ".join(why)


def joints_from_edges(params: Par4Params, edges: EdgeInput, max_closure: float = 1e-3) -> np.ndarray | None:
    """Estimate the joint positions q from the edges (for edge-only goals).

    A_i1(q_i) lies on the leg axis, so on both edge planes: A . n^1 = A . n^2 = -R (seed eq. 4).
    The difference n^1 - n^2 = 2 cos(phi) n_hat gives n_hat . A(q) = 0: with A(q) = a0 + a1 cos q +
    a2 sin q (A evaluated by the model at q = 0, pi/2, pi), b cos q + c sin q = -a has two roots.
    Both may lie on the axis line (the arm circle crosses it twice, a few mm apart along the leg):
    the edges of one leg cannot tell them apart, the closed chains can, so the combination of roots
    with the smallest closure error (:func:`par4_servo.features.leg_geometry`) is kept.
    Returns None if an edge is missing, a leg has no root, or the best closure error exceeds
    ``max_closure`` [m].
    """
    if not edges.valid.all():
        return None
    X_any = params.start_pose
    A = [leg_axes(params, np.full(4, v), X_any)[0] for v in (0.0, 0.5 * math.pi, math.pi)]  # (4, 3) each
    a0 = 0.5 * (A[0] + A[2])
    a1 = 0.5 * (A[0] - A[2])
    a2 = A[1] - a0
    d = edges.n_c[:, 0] - edges.n_c[:, 1]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    roots: list[tuple[float, ...]] = []
    for i in range(4):
        a, b, c = d[i] @ a0[i], d[i] @ a1[i], d[i] @ a2[i]
        rho = math.hypot(b, c)
        if rho == 0.0 or abs(a / rho) > 1.0:
            return None
        phi, half = math.atan2(c, b), math.acos(-a / rho)
        roots.append(tuple({math.remainder(phi + k * half, 2.0 * math.pi) for k in (1, -1)}))
    best, best_err = None, math.inf
    for combo in itertools.product(*roots):
        q = np.array(combo)
        geom, _, _ = leg_geometry(params, q, edges.n_c, edges.valid)
        if geom is not None and geom.closure_error < best_err:
            best, best_err = q, geom.closure_error
    return best if best_err <= max_closure else None


def _pose_text(X: np.ndarray) -> str:
    return f"({X[0]:.4f}, {X[1]:.4f}, {X[2]:.4f} m, {math.degrees(X[3]):.2f} deg)"
