"""The robot's other parts as the tracker expects them in the image, and the sites' weights near them.

Where an arm, a crossbar, the twin leg, another forearm or the nacelle is seen behind, in front of
or across an observed leg, the leg's edge there has another contrast (a mid-grey arm behind the leg
halves it) or another profile (a second border inside the centroid window). Sites there cross the
tracker's hard rules (the contrast threshold, Tukey's cut-off) as the pose moves by micrometres,
and each such flip turns the fitted line: the image features are then not a smooth function of the
pose, which stops the servo short of its goal. The parts' places are known from the joints (the
same prediction the sites are placed from), so each site gets a weight in the line fit that falls
smoothly to 0 as the site nears a part's predicted outline (:func:`site_weights`): a site crosses
no threshold as the pose moves, its weight changes continuously.

The parts (:func:`part_segments`) are the model's axes, in F_c: the twin legs A_i2 B_i2 (radius R),
the arms P_i A_i, the crossbars A_i1 A_i2, and the nacelle as the segments joining the ball joints
that each of its two parts holds (B_1j, B_2j on C1's; B_3j, B_4j on C4's) and the rod C4 C1. The
model does not give the size of the parts other than the legs; the tracker assumes
``part_radius_default`` for them (:class:`par4_vision.config.TrackerConfig`). The observed legs are
occluders of each other (:func:`projected_parts`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from par4_description.geometry import arm_ends, leg_ends, motor_points
from par4_description.params import RobotParams

__all__ = ["part_segments", "projected_parts", "site_weights"]

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
_NEAR = 1e-3  # [m] a part end nearer the camera plane than this is not projected


def part_segments(robot: RobotParams, q: np.ndarray, X: np.ndarray, cRb: np.ndarray, ctb: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The parts other than the observed legs at joints q (4,) and pose X (4,), in F_c
    (p_c = cRb p_b + ctb): -> ends (N, 2, 3) [m], radius (N,) [m] (R for the twin legs, NaN for the
    parts whose size the model does not give)."""
    A, B = leg_ends(robot, q, X)  # (4, 2, 3) each: A_ij, B_ij
    segs = [np.stack((A[:, 1], B[:, 1]), axis=1)]  # twin legs
    segs.append(np.stack((motor_points(robot), arm_ends(robot, q)), axis=1))  # arms
    segs.append(np.stack((A[:, 0], A[:, 1]), axis=1))  # crossbars
    for plate in ((0, 1), (2, 3)):  # C1's part holds B_1j, B_2j; C4's part B_3j, B_4j
        pts = B[list(plate)].reshape(4, 3)
        segs.append(np.array([(pts[a], pts[b]) for a in range(4) for b in range(a + 1, 4)]))
    c4 = np.asarray(X[:3], dtype=float)
    c1 = c4 + robot.nacelle_rod * np.array([-math.sin(X[3]), math.cos(X[3]), 0.0])  # C1 = C4 + h y_e
    segs.append(np.array([(c4, c1)]))
    ends_b = np.concatenate(segs, axis=0)
    radius = np.full(ends_b.shape[0], np.nan)
    radius[:4] = robot.leg_radius
    return ends_b @ np.asarray(cRb, dtype=float).T + np.asarray(ctb, dtype=float), radius


def projected_parts(
    K: np.ndarray, axis_ends: np.ndarray, leg_radius: float, parts: np.ndarray, part_radius: np.ndarray,
    default_radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image of the occluders: the 4 observed legs (axis_ends (4, 2, 3), radius leg_radius) then the
    parts (N, 2, 3) (radius part_radius, NaN: default_radius), in F_c [m] ->
    ends (4 + N, 2, 2) [px], half-widths (4 + N, 2) [px] at each end (f r / z), usable (4 + N,) bool
    (both ends in front of the camera)."""
    seg = np.concatenate((np.asarray(axis_ends, dtype=float), np.asarray(parts, dtype=float)), axis=0)
    r = np.concatenate((np.full(4, float(leg_radius)),
                        np.where(np.isfinite(part_radius), part_radius, float(default_radius))))  # fmt: skip
    z = seg[..., 2]
    ok = (z > _NEAR).all(axis=1) & np.isfinite(seg).all(axis=(1, 2))
    zs = np.where(ok[:, None], z, 1.0)
    h = seg @ np.asarray(K, dtype=float).T
    px = h[..., :2] / zs[..., None]
    f = 0.5 * (K[0, 0] + K[1, 1])
    half = f * r[:, None] / zs
    return np.where(ok[:, None, None], px, 0.0), np.where(ok[:, None], half, 0.0), ok


@njit(**_JIT)
def site_weights(feet, t, leg_of_edge, ends, half, usable, margin, ramp):
    """Each site's weight in its edge's line fit: the sites feet_0 + t (feet_1 - feet_0) of each edge
    (feet (E, 2, 2) [px], t (M,), as the tracker spreads them), leg_of_edge (E,) (the edge's own leg,
    an index into the first 4 occluders, not an occluder of itself), the occluders' ends (N, 2, 2)
    [px], half-widths (N, 2) [px], usable (N,) bool -> (E, M) in [0, 1].

    d: the site's distance to the nearest occluder's outline (its distance to the axis segment less
    the half-width there, linear along the axis); weight s(x) = x^2 (3 - 2 x), x = (d - margin) / ramp
    clipped to [0, 1]: 0 on a part and within ``margin`` px of it, 1 from margin + ramp on, with a
    continuous slope (a site moving with the pose sees its weight change smoothly)."""
    E, M = feet.shape[0], t.shape[0]
    N = ends.shape[0]
    out = np.ones((E, M))
    sites = np.empty((M, 2))
    inv_ramp = 1.0 / ramp
    for e in range(E):
        lo0 = lo1 = math.inf
        hi0 = hi1 = -math.inf
        for m in range(M):
            for i in range(2):
                sites[m, i] = feet[e, 0, i] + t[m] * (feet[e, 1, i] - feet[e, 0, i])
            lo0, hi0 = min(lo0, sites[m, 0]), max(hi0, sites[m, 0])
            lo1, hi1 = min(lo1, sites[m, 1]), max(hi1, sites[m, 1])
        own = leg_of_edge[e]
        for k in range(N):
            if k == own or not usable[k]:
                continue
            ax, ay = ends[k, 0, 0], ends[k, 0, 1]
            dx, dy = ends[k, 1, 0] - ax, ends[k, 1, 1] - ay
            dd = dx * dx + dy * dy
            h0, h1 = half[k, 0], half[k, 1]
            reach = max(h0, h1) + margin + ramp  # beyond it from every site's box: weight 1, skipped
            if (min(ax, ax + dx) > hi0 + reach or max(ax, ax + dx) < lo0 - reach
                    or min(ay, ay + dy) > hi1 + reach or max(ay, ay + dy) < lo1 - reach):
                continue
            for m in range(M):
                px, py = sites[m, 0] - ax, sites[m, 1] - ay
                a = (px * dx + py * dy) / dd if dd > 0.0 else 0.0
                a = min(max(a, 0.0), 1.0)  # the nearest point of the axis, as a fraction of it
                ex, ey = px - a * dx, py - a * dy
                d = math.sqrt(ex * ex + ey * ey) - (h0 + a * (h1 - h0))
                x = min(max((d - margin) * inv_ramp, 0.0), 1.0)
                w = x * x * (3.0 - 2.0 * x)
                if w < out[e, m]:
                    out[e, m] = w
    return out
