"""Lens distortion at the pixel level for the renderer (numpy only, no ROS).

The scene is drawn in undistorted pixel coordinates (where a cylinder's silhouette is a straight
line, model.md); a ``plumb_bob`` lens (:mod:`par4_description.distortion`, on normalised
coordinates) moves each point to its distorted, image, position. To draw the image, every pixel
centre p_d is taken back to its undistorted position p = g(p_d) and the scene is sampled there.
A signed distance f(p) to a side in undistorted pixels becomes, in image pixels,
f(g(p_d)) / |J_g^T (a, b)| (first order; J_g = dp/dp_d), so the anti-aliased 0.5 level stays
exactly on the side's line mapped through the lens.

:func:`lens_map` computes g and J_g at every pixel centre once per camera (Newton's method on the
whole image, about 0.3 s for 640x480) and keeps the last few in memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from par4_description.distortion import distort, distort_jacobian, undistort
from par4_description.params import CameraParams

__all__ = ["LensMap", "lens_map", "distort_pixels", "undistort_pixels"]


@dataclass(frozen=True, eq=False)
class LensMap:
    """Per-pixel lens data of a camera with distortion.

    undistorted: (H, W, 2) undistorted pixel position (u, v) of each pixel centre (row r, column c
    is at (c, r)); jac: (H, W, 4) J_g = d(u, v)/d(u_d, v_d) there, row-major (j00, j01, j10, j11);
    box: (u_min, v_min, u_max, v_max), a box in undistorted pixels holding the image's undistorted
    region with a margin of 4 px; smax: the largest singular value of J_g over the image (a bound
    on how much the lens stretches a distance, for the kernel's early decisions).
    """

    undistorted: np.ndarray
    jac: np.ndarray
    box: tuple[float, float, float, float]
    smax: float


def _to_normalised(cam: CameraParams, uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, dtype=float)
    return np.stack(((uv[..., 0] - cam.cx) / cam.fx, (uv[..., 1] - cam.cy) / cam.fy), axis=-1)


def _to_pixels(cam: CameraParams, xy: np.ndarray) -> np.ndarray:
    return np.stack((xy[..., 0] * cam.fx + cam.cx, xy[..., 1] * cam.fy + cam.cy), axis=-1)


def distort_pixels(cam: CameraParams, uv: np.ndarray) -> np.ndarray:
    """Undistorted pixel points (..., 2) -> where the lens of ``cam`` puts them in the image (..., 2)."""
    return _to_pixels(cam, distort(_to_normalised(cam, uv), cam.D))


def undistort_pixels(cam: CameraParams, uv_d: np.ndarray) -> np.ndarray:
    """Image pixel points (..., 2) -> undistorted pixel points (..., 2) (NaN where Newton fails)."""
    return _to_pixels(cam, undistort(_to_normalised(cam, uv_d), cam.D))


def lens_map(cam: CameraParams) -> LensMap:
    """The :class:`LensMap` of ``cam`` (cached for the last 4 cameras).

    Raises ValueError naming ``camera.distortion`` when the lens model cannot be inverted over the
    image or folds (its Jacobian is singular or flips) within the image's undistorted region.
    """
    key = (int(cam.width), int(cam.height), cam.fx, cam.fy, cam.cx, cam.cy, tuple(float(d) for d in cam.distortion))
    return _lens_map(key)


@lru_cache(maxsize=4)
def _lens_map(key: tuple) -> LensMap:
    W, H, fx, fy, cx, cy, D = key
    cam = CameraParams(width=W, height=H, fx=fx, fy=fy, cx=cx, cy=cy, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0),
                       distortion=D)  # fmt: skip
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    xy = undistort(_to_normalised(cam, np.stack((uu, vv), axis=-1)), cam.D)
    if not np.all(np.isfinite(xy)):
        raise ValueError(f"camera.distortion: {list(D)} cannot be inverted over the {W}x{H} image")
    jd = distort_jacobian(xy, cam.D)  # normalised: d(x_d)/d(x)
    # pixel space: d(p_d)/d(p) = S jd S^-1 with S = diag(fx, fy); J_g is its inverse
    a00, a01 = jd[..., 0, 0], jd[..., 0, 1] * (fx / fy)
    a10, a11 = jd[..., 1, 0] * (fy / fx), jd[..., 1, 1]
    det = a00 * a11 - a01 * a10
    if not np.all(det > 1e-3):
        raise ValueError(f"camera.distortion: {list(D)} folds the image (lens Jacobian not invertible)")
    jac = np.stack((a11 / det, -a01 / det, -a10 / det, a00 / det), axis=-1)
    und = _to_pixels(cam, xy)
    lo, hi = und.reshape(-1, 2).min(axis=0) - 4.0, und.reshape(-1, 2).max(axis=0) + 4.0
    # the box is where the renderer distorts solids' outlines: the lens must not fold there either
    gu, gv = np.meshgrid(np.linspace(lo[0], hi[0], 64), np.linspace(lo[1], hi[1], 48))
    jb = distort_jacobian(_to_normalised(cam, np.stack((gu, gv), axis=-1)), cam.D)
    if not np.all(jb[..., 0, 0] * jb[..., 1, 1] - jb[..., 0, 1] * jb[..., 1, 0] > 1e-3):
        raise ValueError(f"camera.distortion: {list(D)} folds the image near its border (lens Jacobian not invertible)")
    # largest singular value of each 2x2 J_g: sqrt((|J|_F^2 + sqrt(|J|_F^4 - 4 det^2)) / 2)
    fro2 = np.sum(jac * jac, axis=-1)
    det_g = 1.0 / det
    smax = float(np.sqrt(0.5 * (fro2 + np.sqrt(np.maximum(fro2 * fro2 - 4.0 * det_g * det_g, 0.0)))).max())
    und.setflags(write=False)
    jac.setflags(write=False)
    box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return LensMap(undistorted=und, jac=np.ascontiguousarray(jac), box=box, smax=smax * (1.0 + 1e-9))
