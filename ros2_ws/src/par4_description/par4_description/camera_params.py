"""The camera record: pinhole intrinsics, pose in F_b (ViSP's names: ``bRc``, ``btc``) and the optional
``plumb_bob`` distortion. Loaded by :mod:`.params`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ._arrays import readonly as _readonly


def rpy_to_matrix(rpy: Any) -> np.ndarray:
    """Rotation matrix of extrinsic x-y-z angles: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    rpy: ndarray(3) (roll, pitch, yaw) [rad] -> ndarray(3, 3).
    """
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=float).reshape(3))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx



@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera fixed in F_b, with optional ``plumb_bob`` lens distortion.

    ``position`` is btc [m]; ``rpy`` (roll, pitch, yaw) [rad] gives bRc = Rz Ry Rx.
    ``distortion`` is (k1, k2, p1, p2, k3), the layout of sensor_msgs/CameraInfo ``D`` for
    ``plumb_bob`` (OpenCV's): all zero means an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    rpy: tuple[float, float, float]
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(d != 0.0 for d in self.distortion)

    @cached_property
    def D(self) -> np.ndarray:
        """ndarray(5): plumb_bob coefficients (k1, k2, p1, p2, k3)."""
        return _readonly(np.array(self.distortion, dtype=float))

    @cached_property
    def K(self) -> np.ndarray:
        """ndarray(3, 3): intrinsic matrix."""
        return _readonly(np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]))

    @cached_property
    def K_inv(self) -> np.ndarray:
        """ndarray(3, 3): inverse of K (closed form)."""
        return _readonly(
            np.array(
                [
                    [1.0 / self.fx, 0.0, -self.cx / self.fx],
                    [0.0, 1.0 / self.fy, -self.cy / self.fy],
                    [0.0, 0.0, 1.0],
                ]
            )
        )

    @cached_property
    def bRc(self) -> np.ndarray:
        """ndarray(3, 3): orientation of F_c in F_b (columns: x_c, y_c, z_c in F_b)."""
        return _readonly(rpy_to_matrix(self.rpy))

    @cached_property
    def cRb(self) -> np.ndarray:
        """ndarray(3, 3): orientation of F_b in F_c, cRb = bRc^T."""
        return _readonly(np.ascontiguousarray(self.bRc.T))

    @cached_property
    def btc(self) -> np.ndarray:
        """ndarray(3): origin of F_c in F_b [m]."""
        return _readonly(np.array(self.position, dtype=float))

    @cached_property
    def ctb(self) -> np.ndarray:
        """ndarray(3): origin of F_b in F_c [m], ctb = -cRb btc."""
        return _readonly(-self.cRb @ self.btc)
