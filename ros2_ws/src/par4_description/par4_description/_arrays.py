"""Small array helpers shared by the modules: shape checks and a fast 3-vector cross product."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_array(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``a`` as a float ndarray of exactly ``shape``; ValueError otherwise."""
    arr = np.asarray(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def as_points(a: Any, name: str, last: int = 3) -> np.ndarray:
    """``a`` as a float ndarray of shape (..., last); ValueError otherwise."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != last:
        raise ValueError(f"{name}: expected shape (..., {last}), got {arr.shape}")
    return arr


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (..., 3) x (..., 3) -> (..., 3), with broadcasting.

    Written out because ``np.cross`` costs several microseconds of overhead per call.
    """
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx), axis=-1)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis, with broadcasting: (..., 3), (..., 3) -> (...)."""
    return np.einsum("...k,...k->...", a, b)
