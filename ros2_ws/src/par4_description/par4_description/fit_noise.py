"""How well an edge's line is known from its fit, and the closure spread that follows (pure numpy).

One noise model for every consumer: the vision's leg check (:mod:`par4_vision.consistency`), the
servo's closure check (:mod:`par4_servo.control`) and the servo's settle floor
(:mod:`par4_servo.edge_noise`).

The vision fits each edge as a least-squares line through n sample points spread evenly over l px
of the edge, each off the true line by an independent error of standard deviation sigma; the fit's
RMS residual r estimates sigma^2 = n r^2 / (n - 2) (two line parameters). With the spread
S^2 = n l^2 / 12 of the points along the line, the angle phi and the offset d at the samples'
centre m are uncorrelated, with

    var(phi) = sigma^2 / S^2 = 12 r^2 / ((n - 2) l^2),      var(d) = sigma^2 / n = r^2 / (n - 2).

The unit pixel line p = (cos phi, sin phi, -(cos phi, sin phi) . m) moves by dp/dphi = (t, -t . m)
(t = (-sin phi, cos phi): a turn about m) and dp/dd = (0, 0, -1).

A closure vector (the ball-joint mismatch of seed eq. 6, |A + L u - B| as the vision or the servo
computes it) is a function of the camera normals c_n = K^T p / |K^T p| (seed eq. 2) of the edges
it uses. :func:`closure_sigma` moves each edge's angle and offset by a small step, maps them
through that function by finite differences and sums the four variances per edge as independent:
the RMS magnitude of a 3-D closure error of that covariance (the closure of a leg on its true
edges is near 0, where the magnitude itself is not linear in the noise).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["unit_lines", "fit_variances", "line_steps", "camera_normals", "closure_sigma"]

# finite-difference steps: well inside the linear range, well above rounding
_H_PHI, _H_OFF = 1e-6, 1e-4  # [rad], [px]


def unit_lines(lines: np.ndarray) -> np.ndarray:
    """Pixel lines (..., 3) scaled so that (a, b) is a unit vector (same sign)."""
    lines = np.asarray(lines, dtype=float)
    return lines / np.maximum(np.hypot(lines[..., 0], lines[..., 1]), 1e-300)[..., None]


def fit_variances(residual: np.ndarray, count: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(var(phi) [rad^2], var(d) [px^2]) of least-squares lines (module docstring) from their RMS
    residual [px], the samples kept and the samples' extent l [px], broadcast; inf where fewer than
    3 samples, no extent or a non-finite residual (nothing known)."""
    r = np.asarray(residual, dtype=float)
    n = np.asarray(count, dtype=float)
    length = np.asarray(length, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        known = (n >= 3) & np.isfinite(r)
        var_d = np.where(known, r * r / (n - 2.0), np.inf)
        var_phi = np.where(known & (length > 0.0), 12.0 * var_d / (length * length), np.inf)
    return var_phi, var_d


def line_steps(lines: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dp/dphi, dp/dd) (..., 3) each of unit pixel lines (..., 3) about the samples' centres (..., 2)
    [px] (module docstring)."""
    p = unit_lines(lines)
    t = np.stack((-p[..., 1], p[..., 0]), axis=-1)
    d_phi = np.concatenate((t, -(t * np.asarray(centre, dtype=float)).sum(axis=-1, keepdims=True)), axis=-1)
    d_off = np.broadcast_to(np.array([0.0, 0.0, -1.0]), p.shape)
    return d_phi, d_off


def camera_normals(lines: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel lines (..., 3) -> unit camera normals c_n = K^T p_n / |K^T p_n| (seed eq. 2), same sign."""
    c = np.asarray(lines, dtype=float) @ K
    return c / np.maximum(np.sqrt((c * c).sum(axis=-1, keepdims=True)), 1e-300)


def closure_sigma(closure_vectors: Callable[[np.ndarray], np.ndarray], lines: np.ndarray, centre: np.ndarray,
                  length: np.ndarray, residual: np.ndarray, count: np.ndarray, K: np.ndarray,
                  used: np.ndarray | None = None) -> np.ndarray:
    """The RMS closure error [m] that the edges' fit spread explains, per leg (module docstring).

    closure_vectors: camera normals (V, 4, 2, 3) -> closure vectors (V, 4, 3) [m] (V variants of
    the eight edges); lines (4, 2, 3) pixel lines of the edges (interior on the negative side),
    centre (4, 2, 2) and length (4, 2) the extent of each edge's samples [px], residual (4, 2) RMS
    fit residual [px], count (4, 2) samples kept, K (3, 3); used (4, 2) bool the edges the closure
    depends on (None: all eight; the others are not moved). -> (4,) [m]: inf for a leg whose
    closure moves with an edge of which nothing is known (fewer than 3 samples, no extent) or
    cannot be evaluated.
    """
    p = unit_lines(lines)
    var_phi, var_d = fit_variances(residual, count, length)
    d_phi, d_off = line_steps(p, centre)
    mask = np.ones((4, 2), dtype=bool) if used is None else np.asarray(used, dtype=bool)
    edges = [(i, j) for i in range(4) for j in range(2) if mask[i, j]]
    variants = np.repeat(p[None], 1 + 2 * len(edges), axis=0)  # (V, 4, 2, 3): base, then angle, offset per edge
    for k, (i, j) in enumerate(edges):
        variants[1 + 2 * k, i, j] += _H_PHI * d_phi[i, j]
        variants[2 + 2 * k, i, j] += _H_OFF * d_off[i, j]
    total = np.zeros(4)
    # a leg whose edges give no direction (n^1 x n^2 = 0) has a NaN closure vector: inf below
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        vec = np.asarray(closure_vectors(camera_normals(variants, K)), dtype=float)  # (V, 4, 3)
        for k, (i, j) in enumerate(edges):
            for row, var, h in ((1 + 2 * k, var_phi[i, j], _H_PHI), (2 + 2 * k, var_d[i, j], _H_OFF)):
                jac2 = (((vec[row] - vec[0]) / h) ** 2).sum(axis=-1)  # (4,): this parameter, every leg
                total += np.where(jac2 == 0.0, 0.0, var * jac2)  # a leg that does not move gets nothing
    return np.sqrt(np.where(np.isfinite(total), total, np.inf))
