"""The edges of each leg against the joints' prediction (pure numpy): is the tracker on the leg?

For leg i the model, at the joints, gives the axis ends A = A_i1 and B = B_i1 in F_c (A from the
joints alone, B through the pose of the forward geometric model). A pair of edges found on the
leg satisfies, to the calibration errors (model.md "Edges of a leg", :mod:`par4_description.lines`):

- arm end: each edge's interpretation plane is tangent to the leg, ``A . c_n^j = -R`` (seed eq. 4);
  ``arm_error`` = max_j |A . c_n^j + R| [m], the distance of A from the plane less R;
- closure: the leg direction from the two edges, u = -(n^1 x n^2) / |n^1 x n^2|, closes the chain,
  A + L u = B (seed eq. 6, the ball-joint mismatch the servo refuses beyond its
  ``max_closure_error``); ``closure_error`` = |A + L u - B| [m], L = |B - A|.

Edges on another feature (the twin leg, an arm's border, a part behind the leg) fail one of them;
the direction from two nearly parallel planes is sensitive (a leg 1.6 m away: 0.1 px on one edge
turns u by about 1 deg, 14 mm at the ball joint), so the closure also catches an edge biased by a
neighbouring border before the servo has to refuse the whole frame.

That sensitivity also makes the closure noisy (image noise sigma 8: median 5 mm, 99th percentile
21-25 mm, tails beyond 30 mm on single frames): :func:`closure_sigma` is the spread the fit of this
frame's edges explains (:func:`par4_description.fit_noise.closure_sigma`, the servo's closure check
uses the same statistic), so the check can accept what the noise explains and refuse what it does not.
"""

from __future__ import annotations

import numpy as np

from par4_description import fit_noise
from par4_description.fit_noise import camera_normals
from par4_description.lines import leg_direction_from_edges

__all__ = ["joint_consistency", "camera_normals", "closure_sigma"]


def joint_consistency(c_n: np.ndarray, axis_ends: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """c_n (L, 2, 3) oriented unit edge normals of legs whose two edges are distinct (the tracker's
    leg check), axis_ends (L, 2, 3) (A_i1, B_i1) in F_c [m], radius R [m] -> (arm_error (L,),
    closure_error (L,)) [m]."""
    A, B = axis_ends[:, 0], axis_ends[:, 1]
    arm = np.abs((A[:, None, :] * c_n).sum(axis=-1) + radius).max(axis=1)
    u = leg_direction_from_edges(c_n)
    d = B - A
    length = np.sqrt((d * d).sum(axis=1))
    r = (length[:, None] * u) - d
    return arm, np.sqrt((r * r).sum(axis=1))


def closure_sigma(lines: np.ndarray, segments: np.ndarray, residual: np.ndarray, count: np.ndarray,
                  K: np.ndarray, axis_ends: np.ndarray) -> np.ndarray:
    """The closure error's RMS [m] that the edges' fit spread explains, per leg (the closure of
    :func:`joint_consistency`).

    lines (4, 2, 3) pixel lines of the legs' edges (interior on the negative side), segments
    (4, 2, 2, 2) the image extent of each edge's samples [px], residual (4, 2) RMS fit residual
    [px], count (4, 2) samples kept, K (3, 3), axis_ends (4, 2, 3) (A_i1, B_i1) in F_c [m].
    :func:`par4_description.fit_noise.closure_sigma` with the closure vector A + L u - B of each leg
    (its own two edges); inf where an edge has fewer than 3 samples or no extent (nothing known: the
    fixed limit alone decides).
    """
    seg = np.asarray(segments, dtype=float)
    length = np.sqrt(((seg[..., 1, :] - seg[..., 0, :]) ** 2).sum(axis=-1))
    ends = np.asarray(axis_ends, dtype=float)
    d = ends[:, 1] - ends[:, 0]
    L = np.sqrt((d * d).sum(axis=-1))[:, None]

    def vectors(c_n: np.ndarray) -> np.ndarray:
        return L * leg_direction_from_edges(c_n) - d

    return fit_noise.closure_sigma(vectors, lines, seg.mean(axis=-2), length, residual, count, K)
