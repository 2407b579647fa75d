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
"""

from __future__ import annotations

import numpy as np

from par4_description.lines import leg_direction_from_edges

__all__ = ["joint_consistency", "camera_normals"]


def camera_normals(lines: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel lines (..., 3) -> unit camera normals c_n = K^T p_n / |K^T p_n| (seed eq. 2), same sign."""
    c = lines @ K
    return c / np.maximum(np.sqrt((c * c).sum(axis=-1, keepdims=True)), 1e-300)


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
