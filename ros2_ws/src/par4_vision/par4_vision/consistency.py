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
21-25 mm, tails beyond 30 mm on single frames): :func:`closure_sigma` propagates each edge's fit
spread (its RMS residual over its sample count and extent, angle and offset) to the closure, so
the check can accept what the noise of this frame explains and refuse what it does not.
"""

from __future__ import annotations

import numpy as np

from par4_description.lines import leg_direction_from_edges

__all__ = ["joint_consistency", "camera_normals", "closure_sigma"]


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


def closure_sigma(lines: np.ndarray, segments: np.ndarray, residual: np.ndarray, count: np.ndarray,
                  K: np.ndarray, axis_ends: np.ndarray) -> np.ndarray:
    """The closure error's standard deviation [m] that the edges' fit spread explains, per leg.

    lines (L, 2, 3) pixel lines of the legs' edges (interior on the negative side), segments
    (L, 2, 2, 2) the image extent of each edge's samples [px], residual (L, 2) RMS fit residual
    [px], count (L, 2) samples kept, K (3, 3), axis_ends (L, 2, 3) (A_i1, B_i1) in F_c [m].
    A least-squares line through n points spread evenly over a length l with residual r has
    var(angle) = 12 r^2 / ((n - 2) l^2) about their centre and var(offset) = r^2 / (n - 2); the four
    are mapped to the closure vector A + L u - B by finite differences and summed as independent
    (the magnitude's spread for a 3-D error of that covariance). inf where an edge has fewer than
    3 samples or no extent (nothing known: the fixed limit alone decides).
    """
    lines = np.asarray(lines, dtype=float)
    p = lines / np.maximum(np.hypot(lines[..., 0], lines[..., 1]), 1e-300)[..., None]
    seg = np.asarray(segments, dtype=float)
    centre = seg.mean(axis=-2)  # (L, 2, 2)
    length = np.sqrt(((seg[..., 1, :] - seg[..., 0, :]) ** 2).sum(axis=-1))  # (L, 2)
    n = np.asarray(count, dtype=float)
    r = np.asarray(residual, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        var_d = np.where(n >= 3, r * r / (n - 2.0), np.inf)
        var_phi = np.where((n >= 3) & (length > 0.0), 12.0 * var_d / (length * length), np.inf)
    t = np.stack((-p[..., 1], p[..., 0]), axis=-1)  # (L, 2, 2) along each line
    d_phi = np.concatenate((t, -(t * centre).sum(axis=-1, keepdims=True)), axis=-1)  # turn about the centre
    d_off = np.broadcast_to(np.array([0.0, 0.0, -1.0]), p.shape)  # shift along the normal
    h_phi, h_off = 1e-6, 1e-4  # [rad], [px]: well inside the linear range, well above rounding
    variants = np.repeat(p[:, None], 5, axis=1)  # (L, 5, 2, 3): base, then edge 1 angle, offset, edge 2 ...
    for j in range(2):
        variants[:, 1 + 2 * j, j] += h_phi * d_phi[:, j]
        variants[:, 2 + 2 * j, j] += h_off * d_off[:, j]
    u = leg_direction_from_edges(camera_normals(variants, K))  # (L, 5, 3)
    A, B = axis_ends[:, 0], axis_ends[:, 1]
    d = B - A
    length3 = np.sqrt((d * d).sum(axis=-1))
    vec = length3[:, None, None] * u - d[:, None, :]  # closure vectors (L, 5, 3)
    jac = (vec[:, 1:] - vec[:, :1]) / np.array([h_phi, h_off, h_phi, h_off])[None, :, None]  # (L, 4, 3)
    var = np.stack((var_phi[:, 0], var_d[:, 0], var_phi[:, 1], var_d[:, 1]), axis=1)  # (L, 4)
    with np.errstate(invalid="ignore"):
        total = (var * (jac * jac).sum(axis=-1)).sum(axis=1)
    return np.sqrt(np.where(np.isfinite(total), total, np.inf))
