"""Lens distortion, ``plumb_bob`` (Brown-Conrady with k1 k2 p1 p2 k3, CameraInfo ``D``).

Works on normalised coordinates (x, y) = (X/Z, Y/Z). The model, as sensor_msgs/CameraInfo and
OpenCV define it for ``plumb_bob``, with r^2 = x^2 + y^2:

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

A cylinder's silhouette is a straight line only in undistorted coordinates, so the renderer
distorts and the vision undistorts before it fits lines.
"""

from __future__ import annotations

import numpy as np

__all__ = ["distort", "undistort", "distort_jacobian"]


def _coefficients(D: np.ndarray) -> tuple[float, float, float, float, float]:
    d = np.asarray(D, dtype=float).reshape(-1)
    if d.size != 5:
        raise ValueError(f"D: expected 5 plumb_bob coefficients (k1 k2 p1 p2 k3), got {d.size}")
    if not np.all(np.isfinite(d)):
        raise ValueError("D: coefficients must be finite")
    k1, k2, p1, p2, k3 = (float(v) for v in d)
    return k1, k2, p1, p2, k3


def distort(xy: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Undistorted normalised points (..., 2) -> distorted normalised points (..., 2)."""
    k1, k2, p1, p2, k3 = _coefficients(D)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack((xd, yd), axis=-1)


def distort_jacobian(xy: np.ndarray, D: np.ndarray) -> np.ndarray:
    """d(x_d, y_d)/d(x, y) at undistorted points (..., 2) -> (..., 2, 2)."""
    k1, k2, p1, p2, k3 = _coefficients(D)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    j = np.empty(xy.shape[:-1] + (2, 2))
    j[..., 0, 0] = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x
    j[..., 0, 1] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    j[..., 1, 0] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    j[..., 1, 1] = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x
    return j


def undistort(xy_d: np.ndarray, D: np.ndarray, iterations: int = 20, tol: float = 1e-14) -> np.ndarray:
    """Distorted normalised points (..., 2) -> undistorted (..., 2), by Newton's method.

    Starts at the distorted point; converges in a few steps for the distortion of real lenses
    over their image. Points where it does not converge within ``iterations`` come out NaN.
    """
    xy_d = np.asarray(xy_d, dtype=float)
    if not np.any(np.asarray(D, dtype=float)):
        return xy_d.copy()
    xy = xy_d.copy()
    for _ in range(iterations):
        r = distort(xy, D) - xy_d
        if np.all(np.abs(r[np.isfinite(r)]) < tol):
            break
        j = distort_jacobian(xy, D)
        det = j[..., 0, 0] * j[..., 1, 1] - j[..., 0, 1] * j[..., 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (j[..., 1, 1] * r[..., 0] - j[..., 0, 1] * r[..., 1]) / det
            dy = (-j[..., 1, 0] * r[..., 0] + j[..., 0, 0] * r[..., 1]) / det
        xy = xy - np.stack((dx, dy), axis=-1)
    bad = np.any(np.abs(distort(xy, D) - xy_d) > 1e-9, axis=-1)
    xy[bad] = np.nan
    return xy
