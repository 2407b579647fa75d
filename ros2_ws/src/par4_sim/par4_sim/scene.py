"""The solids the simulator shows, in the base frame F_b (numpy only; shared by the renderer and markers).

The robot is drawn as cylinders (the four arms P_i A_i, the four elbow crossbars A_i1 A_i2, the
eight forearm legs A_ij B_ij of radius R, the nacelle rod C4 C1) and two flat plates (the C4 and
C1 parts of the nacelle, holding the ball joints B_ij). Geometry and names follow model.md; the
visual sizes that the model does not fix (arm radius, plate margin...) are in :class:`Appearance`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from par4_description.geometry import arm_ends, leg_ends, motor_axes, motor_points
from par4_description.params import Par4Params, RobotParams

__all__ = ["Appearance", "RobotSolids", "robot_solids", "plate_outlines", "offset_convex", "convex_hull"]


@dataclass(frozen=True)
class Appearance:
    """Visual sizes [m] and grey levels [0-255] of the drawn solids (not part of the model).

    Legs are lighter than the background (the vision relies on that polarity); arms and the
    nacelle are mid grey. Cylinders are shaded ``edge + amp * profile`` across their width.
    """

    arm_radius: float = 0.015
    crossbar_radius: float = 0.010
    rod_radius: float = 0.012
    rod_drop: float = 0.006  # the rod sits this much below the plates (drawn over them)
    plate_margin: float = 0.018  # plate outline beyond the ball-joint centres
    background: float = 50.0  # mean grey level, with a mild gradient
    background_gradient: float = 14.0  # grey levels from top to bottom (and half of it across)
    leg_edge: float = 178.0  # grey level of a leg at its silhouette
    leg_amp: float = 40.0  # extra brightness at the middle of a leg
    arm_edge: float = 112.0
    arm_amp: float = 22.0
    crossbar_edge: float = 118.0
    crossbar_amp: float = 18.0
    rod_edge: float = 120.0
    rod_amp: float = 20.0
    plate_c4: float = 128.0
    plate_c1: float = 138.0
    distractor: float = 200.0
    rim: float = 1.0  # [px] band along a cylinder's silhouette kept at the edge grey level


@dataclass(frozen=True, eq=False)
class RobotSolids:
    """The solids of one robot state in F_b [m].

    legs: (4, 2, 2, 3) [forearm i, leg j, end (A_ij, B_ij)]; arms: (4, 2, 3) (P_i, A_i);
    crossbars: (4, 2, 3) (A_i1, A_i2); rod: (2, 3) (C4, C1 lowered by ``rod_drop``);
    plates: (C4 part, C1 part), each (M, 3) convex outline in the nacelle plane, counter-clockwise
    seen from above; tool_angle: beta = kappa theta [rad] (display only).
    """

    legs: np.ndarray
    arms: np.ndarray
    crossbars: np.ndarray
    rod: np.ndarray
    plates: tuple[np.ndarray, np.ndarray]
    tool_angle: float


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2D points (N, 2) -> (M, 2), counter-clockwise (monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, dtype=float)})
    if len(pts) < 3:
        return np.array(pts)

    def turn(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def offset_convex(poly: np.ndarray, margin: float) -> np.ndarray:
    """Counter-clockwise convex polygon (M, 2) with every side moved outward by ``margin``: -> (M, 2)."""
    p = np.asarray(poly, dtype=float)
    d = np.roll(p, -1, axis=0) - p  # side k from p_k to p_k+1
    nrm = np.stack((d[:, 1], -d[:, 0]), axis=1) / np.linalg.norm(d, axis=1, keepdims=True)  # outward (ccw)
    c = np.einsum("ij,ij->i", nrm, p) + margin  # side k: nrm_k . x = c_k
    out = np.empty_like(p)
    for k in range(len(p)):  # vertex k is where sides k-1 and k meet
        A = np.stack((nrm[k - 1], nrm[k]))
        out[k] = np.linalg.solve(A, np.array([c[k - 1], c[k]]))
    return out


def plate_outlines(robot: RobotParams, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Outlines of the C4 and C1 parts relative to C4 and C1 (in F_b, z = 0): two (M, 3).

    Each part translates without rotating (b_i and z_pi are fixed in F_b), so its outline relative
    to its centre is constant: the convex hull of its centre and its four ball joints
    B_ij - C = b_i -/+ (H_i/2) z_pi, moved out by ``margin``.
    """
    half = (0.5 * robot.parallelogram_widths)[:, None] * motor_axes(robot)  # (4, 3)
    out = []
    for legs in ((2, 3), (0, 1)):  # C4 part holds legs 3, 4; C1 part legs 1, 2
        pts = [np.zeros(2)]
        for i in legs:
            pts += [(robot.b[i] - half[i])[:2], (robot.b[i] + half[i])[:2]]
        poly = offset_convex(convex_hull(np.array(pts)), margin)
        out.append(np.column_stack((poly, np.zeros(len(poly)))))
    return out[0], out[1]


def robot_solids(
    params: Par4Params,
    q: np.ndarray,
    X: np.ndarray,
    appearance: Appearance | None = None,
    outlines: tuple[np.ndarray, np.ndarray] | None = None,
) -> RobotSolids:
    """Solids at joints q (4,) [rad] and pose X (4,) (x, y, z [m], theta [rad]) of C4.

    ``outlines`` (from :func:`plate_outlines`) may be passed to save recomputing them.
    """
    app = appearance or Appearance()
    robot = params.robot
    q = np.asarray(q, dtype=float)
    X = np.asarray(X, dtype=float)
    A, B = leg_ends(robot, q, X)
    legs = np.stack((A, B), axis=2)  # (4, 2, 2, 3)
    arms = np.stack((motor_points(robot), arm_ends(robot, q)), axis=1)
    crossbars = A.copy()
    c4 = X[:3]
    c1 = c4 + robot.nacelle_rod * np.array([-np.sin(X[3]), np.cos(X[3]), 0.0])
    drop = np.array([0.0, 0.0, app.rod_drop])
    rod = np.stack((c4 - drop, c1 - drop))
    if outlines is None:
        outlines = plate_outlines(robot, app.plate_margin)
    plates = (outlines[0] + c4, outlines[1] + c1)
    return RobotSolids(
        legs=legs, arms=arms, crossbars=crossbars, rod=rod, plates=plates, tool_angle=float(robot.kappa * X[3])
    )
