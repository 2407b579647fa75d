"""Small array helpers shared by the modules: shape checks and a fast 3-vector cross product."""

from __future__ import annotations

from typing import Any

import numpy as np


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only (in place) and returned: the records' arrays are shared, never written."""
    a.setflags(write=False)
    return a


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


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
# _SKEW_OF[j, 3 i + k] = eps_ijk, so that (a @ _SKEW_OF).reshape(..., 3, 3) = [a]x.
_SKEW_OF = np.ascontiguousarray(_LEVI_CIVITA.transpose(1, 0, 2).reshape(3, 9))


def skew_of(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices [a]x of (..., 3) vectors -> (..., 3, 3) (no shape check)."""
    return (a @ _SKEW_OF).reshape(a.shape[:-1] + (3, 3))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (..., 3) x (..., 3) -> (..., 3), with broadcasting.

    Computed as [a]x b with matmul: a few times faster than ``np.cross`` on small arrays.
    """
    return (skew_of(a) @ b[..., None])[..., 0]


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis, with broadcasting: (..., k), (..., k) -> (...)."""
    return (a * b).sum(axis=-1)
