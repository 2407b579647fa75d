"""Leg axes and cylinder edges in the camera frame (seed Sec. III, eqs. 1-5; model.md "Edges").

Edge convention (stated once, used everywhere): for the observed leg i1 of forearm i, with axis
point A = A_i1 and unit direction u = u_i (from A_i1 towards B_i1), both in F_c,

    n_vec = A x u,   n = |n_vec|,   n_hat = n_vec / n,   sin(phi) = R / n,
    cos(phi) = sqrt(n^2 - R^2) / n,
    n^1 =  cos(phi) n_hat - sin(phi) (u x n_hat)        (seed eq. 3, corrected: u x n_hat)
    n^2 = -cos(phi) n_hat - sin(phi) (u x n_hat)

so that n^j . u = 0, |n^j| = 1 and A . n^j = -R (seed eq. 4): the leg's interior is on the
negative side of both edges. Edge 1 is the one with n^j . n_hat > 0; n_hat is parallel to a x b
where a, b are the normalised projections of A_i1, B_i1. Edge arrays are (4, 2, 3) [leg, edge].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._arrays import as_array, as_points, cross
from .camera import CameraModel
from .geometry import igm, leg_ends

if TYPE_CHECKING:
    from .params import Par4Params

__all__ = [
    "leg_axes",
    "edge_normals",
    "cylinder_edge_normals",
    "leg_direction_from_edges",
    "ModelEdges",
    "model_edges",
    "orient_line",
]


def leg_axes(params: Par4Params, q: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axes of the observed legs i1 in F_c: -> (A_c, u_c), each (4, 3).

    A_c: the point A_i1 in F_c [m] (seed eq. 5); u_c: unit direction of A_i1 B_i1 in F_c (seed eq. 6).
    """
    A, B = leg_ends(params.robot, q, X)
    cam = params.camera
    A_c = A[:, 0] @ cam.cRb.T + cam.ctb
    d = (B[:, 0] - A[:, 0]) @ cam.cRb.T
    return A_c, d / np.linalg.norm(d, axis=1, keepdims=True)


def edge_normals(A_c: np.ndarray, u_c: np.ndarray, radius: float) -> np.ndarray:
    """Interpretation-plane normals of the two edges of each leg (seed eq. 3 as corrected in model.md).

    A_c (4, 3) point on each axis, u_c (4, 3) unit axis directions, radius R [m] -> (4, 2, 3),
    with the sign and label conventions of the module docstring. Raises ValueError if an axis
    passes within R of the camera centre (n <= R: the camera is inside the cylinder or on its
    axis, the edges do not exist).
    """
    A_c = as_array(A_c, (4, 3), "A_c")
    u_c = as_array(u_c, (4, 3), "u_c")
    n_vec = cross(A_c, u_c)
    n = np.sqrt(np.einsum("ij,ij->i", n_vec, n_vec))
    if not (n > radius).all():
        i = int(np.argmin(n - radius))
        raise ValueError(
            f"leg {i + 1}: axis passes within R of the camera centre (n = {n[i]:.3g} m <= R = {radius:.3g} m)"
        )
    n_hat = n_vec / n[:, None]
    w = cross(u_c, n_hat)
    s = radius / n
    c = np.sqrt(n * n - radius * radius) / n
    cn = c[:, None] * n_hat
    sw = s[:, None] * w
    return np.stack((cn - sw, -cn - sw), axis=1)


def cylinder_edge_normals(A_c: np.ndarray, u_c: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge normals of N cylinders (model.md "Edges of a leg", seed eq. 3 corrected): the form of
    :func:`edge_normals` for any N that marks, rather than refuses, an axis seen through.

    A_c (N, 3) axis points, u_c (N, 3) unit directions, radius (N,) -> (n (N, 2, 3), valid (N,)).
    ``n[:, 0]`` is n^1 (n^1 . n_hat > 0), ``n[:, 1]`` is n^2; A . n^j = -R. ``valid`` is False
    where the axis passes within R of the camera centre (no edges; n is then NaN-free garbage).
    """
    n_vec = _rows_cross(A_c, u_c)
    n = np.linalg.norm(n_vec, axis=1)
    valid = n > radius * (1.0 + 1e-9)
    n_safe = np.where(valid, n, 1.0)
    n_hat = n_vec / n_safe[:, None]
    w = _rows_cross(u_c, n_hat)
    s = np.where(valid, radius / n_safe, 0.0)
    c = np.sqrt(np.maximum(1.0 - s * s, 0.0))
    cn, sw = c[:, None] * n_hat, s[:, None] * w
    out = np.empty((len(cn), 2, 3))
    np.subtract(cn, sw, out=out[:, 0])
    np.subtract(-cn, sw, out=out[:, 1])
    return out, valid


def _rows_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (N, 3) x (N, 3) (np.cross has a large per-call overhead; kept apart from
    _arrays.cross so that the renderer's edges stay bit for bit what they are)."""
    out = np.empty((len(a), 3))
    np.subtract(a[:, 1] * b[:, 2], a[:, 2] * b[:, 1], out=out[:, 0])
    np.subtract(a[:, 2] * b[:, 0], a[:, 0] * b[:, 2], out=out[:, 1])
    np.subtract(a[:, 0] * b[:, 1], a[:, 1] * b[:, 0], out=out[:, 2])
    return out


def leg_direction_from_edges(n: np.ndarray) -> np.ndarray:
    """Leg directions from their two edges: (4, 2, 3) -> (4, 3), u = -(n^1 x n^2) / |n^1 x n^2|.

    The sign follows from the label convention (n^1 x n^2 = -2 sin(phi) cos(phi) u).
    Works for any leading shape (..., 2, 3) -> (..., 3).
    """
    n = as_points(n, "n")
    if n.ndim < 2 or n.shape[-2] != 2:
        raise ValueError(f"n: expected shape (..., 2, 3), got {n.shape}")
    m = cross(n[..., 0, :], n[..., 1, :])
    return -m / np.linalg.norm(m, axis=-1, keepdims=True)


def orient_line(n: np.ndarray, interior_point: np.ndarray) -> np.ndarray:
    """Flip lines so that ``interior_point`` lies on their negative side.

    n (..., 3) line normals (camera or pixel space); interior_point (..., 2) or (..., 3): a point of
    the leg's image in the same space ((x, y) or (u, v) with 1 appended when 2-vectors).
    Returns n or -n per line, so that n . p < 0 (the module's convention). Broadcasts.
    """
    n = as_points(n, "n")
    p = np.asarray(interior_point, dtype=float)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(f"interior_point: expected shape (..., 2) or (..., 3), got {p.shape}")
    side = n[..., 0] * p[..., 0] + n[..., 1] * p[..., 1] + n[..., 2] * (p[..., 2] if p.shape[-1] == 3 else 1.0)
    return np.where((side > 0.0)[..., None], -n, n)


@dataclass(frozen=True, eq=False)
class ModelEdges:
    """Edges of the four observed legs predicted by the model at (q, X).

    n_c: (4, 2, 3) camera-frame edge normals c_n^j; n_p: (4, 2, 3) pixel edge normals p_n^j;
    A_c, B_c: (4, 3) axis ends A_i1, B_i1 in F_c [m]; u_c: (4, 3) leg directions in F_c;
    end_pixels: (4, 2, 2) projections of (A_i1, B_i1) [px]; visible: (4,) both ends in front of
    the camera and inside the image; q: (4,) and X: (4,) used.
    """

    n_c: np.ndarray
    n_p: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    u_c: np.ndarray
    end_pixels: np.ndarray
    visible: np.ndarray
    q: np.ndarray
    X: np.ndarray


def model_edges(
    params: Par4Params, q: np.ndarray | None, X: np.ndarray, camera: CameraModel | None = None
) -> ModelEdges:
    """Predicted edges at pose X with joints q (None: q = igm(X)) (seed eqs. 1-5).

    Raises UnreachablePoseError (q None and X unreachable) or ValueError (degenerate edge).
    """
    X = as_array(X, (4,), "X")
    q = igm(params.robot, X) if q is None else as_array(q, (4,), "q")
    cam = camera if camera is not None else CameraModel(params.camera)
    A, B = leg_ends(params.robot, q, X)
    ends_c = cam.to_camera(np.stack((A[:, 0], B[:, 0]), axis=1))  # (4, 2, 3)
    A_c, B_c = ends_c[:, 0], ends_c[:, 1]
    d = B_c - A_c
    u_c = d / np.linalg.norm(d, axis=1, keepdims=True)
    n_c = edge_normals(A_c, u_c, params.robot.leg_radius)
    n_p = cam.pixel_line_from_camera(n_c)
    px = cam.project(ends_c)
    visible = np.all(cam.in_image(px) & (ends_c[..., 2] > 0.0), axis=1)
    return ModelEdges(n_c=n_c, n_p=n_p, A_c=A_c, B_c=B_c, u_c=u_c, end_pixels=px, visible=visible, q=q, X=X)
