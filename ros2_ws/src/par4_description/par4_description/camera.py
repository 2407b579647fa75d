"""Pinhole camera fixed in F_b: frame changes, projection and image-line conversions.

Points map as p_c = cRb p_b + ctb (ViSP naming, see :mod:`par4_description.params`).
An image line is a unit 3-vector: in the camera frame c_n (normalised coordinates,
c_n . (x, y, 1) = 0, seed eq. 1) or in pixels p_n (p_n . (u, v, 1) = 0), related by seed eq. (2):
p_n = K^-T c_n / |K^-T c_n|, c_n = K^T p_n / |K^T p_n|. Both conversions keep the sign, so the
side convention of the edges (interior on the negative side) holds in both spaces.
"""

from __future__ import annotations

import numpy as np

from ._arrays import as_points
from .params import CameraParams

__all__ = ["CameraModel"]


class CameraModel:
    """Camera model built from :class:`CameraParams`; all methods accept (..., k) arrays."""

    def __init__(self, camera_params: CameraParams) -> None:
        self.params = camera_params
        self.K: np.ndarray = camera_params.K
        self.K_inv: np.ndarray = camera_params.K_inv
        self.cRb: np.ndarray = camera_params.cRb
        self.ctb: np.ndarray = camera_params.ctb
        self.bRc: np.ndarray = camera_params.bRc
        self.btc: np.ndarray = camera_params.btc
        self.width: int = camera_params.width
        self.height: int = camera_params.height

    def to_camera(self, points_b: np.ndarray) -> np.ndarray:
        """Points F_b -> F_c: (..., 3) -> (..., 3), p_c = cRb p_b + ctb."""
        p = as_points(points_b, "points_b")
        return p @ self.cRb.T + self.ctb

    def to_base(self, points_c: np.ndarray) -> np.ndarray:
        """Points F_c -> F_b: (..., 3) -> (..., 3), p_b = bRc p_c + btc."""
        p = as_points(points_c, "points_c")
        return p @ self.bRc.T + self.btc

    def vector_to_camera(self, v_b: np.ndarray) -> np.ndarray:
        """Free vectors F_b -> F_c: (..., 3) -> (..., 3), v_c = cRb v_b."""
        return as_points(v_b, "v_b") @ self.cRb.T

    def vector_to_base(self, v_c: np.ndarray) -> np.ndarray:
        """Free vectors F_c -> F_b: (..., 3) -> (..., 3), v_b = bRc v_c."""
        return as_points(v_c, "v_c") @ self.bRc.T

    def project(self, points_c: np.ndarray) -> np.ndarray:
        """Pinhole projection of camera-frame points: (..., 3) -> pixels (..., 2).

        (u, v) = (fx x/z + cx, fy y/z + cy); points with z <= 0 (behind the camera) give NaN.
        """
        p = as_points(points_c, "points_c")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0.0, 1.0 / z, np.nan)
        c = self.params
        return np.stack((c.fx * p[..., 0] * inv + c.cx, c.fy * p[..., 1] * inv + c.cy), axis=-1)

    def pixel_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> homogeneous normalised coordinates (..., 3) = K^-1 (u, v, 1)."""
        uv = as_points(uv, "uv", 2)
        c = self.params
        return np.stack(((uv[..., 0] - c.cx) / c.fx, (uv[..., 1] - c.cy) / c.fy, np.ones(uv.shape[:-1])), axis=-1)

    def normalized_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Normalised coordinates (..., 2) or homogeneous (..., 3) (divided by the last) -> pixels (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        if xy.ndim < 1 or xy.shape[-1] not in (2, 3):
            raise ValueError(f"xy: expected shape (..., 2) or (..., 3), got {xy.shape}")
        if xy.shape[-1] == 3:
            xy = xy[..., :2] / xy[..., 2:3]
        c = self.params
        return np.stack((c.fx * xy[..., 0] + c.cx, c.fy * xy[..., 1] + c.cy), axis=-1)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(..., 2) pixels -> (...) bool: inside [margin, width - margin] x [margin, height - margin]."""
        uv = as_points(uv, "uv", 2)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= margin) & (u <= self.width - margin) & (v >= margin) & (v <= self.height - margin)

    def pixel_line_from_camera(self, c_n: np.ndarray) -> np.ndarray:
        """Camera-frame line normals (..., 3) -> unit pixel line normals (..., 3) (seed eq. 2).

        p_n = K^-T c_n / |K^-T c_n|.
        """
        n = as_points(c_n, "c_n")
        p = n @ self.K_inv  # row-wise K^-T n
        return p / np.linalg.norm(p, axis=-1, keepdims=True)

    def camera_line_from_pixel(self, p_n: np.ndarray) -> np.ndarray:
        """Pixel line normals (..., 3) -> unit camera-frame line normals (..., 3) (seed eq. 2).

        c_n = K^T p_n / |K^T p_n|.
        """
        n = as_points(p_n, "p_n")
        c = n @ self.K  # row-wise K^T n
        return c / np.linalg.norm(c, axis=-1, keepdims=True)
