"""The image outlines of the renderer's solids as convex pixel polygons, in numpy (no ROS).

A cylinder seen by a pinhole camera is bounded by its two contour generators ``A + R n^j + s u``
(the tangent planes through the camera centre, model.md "Edges of a leg"): in the image they are
exactly the edge lines ``p_n^j`` of model.md. :func:`cylinder_edge_normals` gives their normals
(the renderer uses the compiled form, :func:`par4_sim.sim_kernels.cylinder_outlines`, which follows
the same rule); :func:`polygon_sides` gives the sides of a flat solid's polygon.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cylinder_edge_normals", "polygon_sides"]


def cylinder_edge_normals(A_c: np.ndarray, u_c: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge normals of N cylinders (model.md "Edges of a leg", seed eq. 3 corrected).

    A_c (N, 3) axis points, u_c (N, 3) unit directions, radius (N,) -> (n (N, 2, 3), valid (N,)).
    ``n[:, 0]`` is n^1 (n^1 . n_hat > 0), ``n[:, 1]`` is n^2; A . n^j = -R. ``valid`` is False
    where the axis passes within R of the camera centre (no edges; n is then NaN-free garbage).
    """
    n_vec = _cross(A_c, u_c)
    n = np.linalg.norm(n_vec, axis=1)
    valid = n > radius * (1.0 + 1e-9)
    n_safe = np.where(valid, n, 1.0)
    n_hat = n_vec / n_safe[:, None]
    w = _cross(u_c, n_hat)
    s = np.where(valid, radius / n_safe, 0.0)
    c = np.sqrt(np.maximum(1.0 - s * s, 0.0))
    cn, sw = c[:, None] * n_hat, s[:, None] * w
    out = np.empty((len(cn), 2, 3))
    np.subtract(cn, sw, out=out[:, 0])
    np.subtract(-cn, sw, out=out[:, 1])
    return out, valid


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (N, 3) x (N, 3) (np.cross has a large per-call overhead)."""
    out = np.empty((len(a), 3))
    np.subtract(a[:, 1] * b[:, 2], a[:, 2] * b[:, 1], out=out[:, 0])
    np.subtract(a[:, 2] * b[:, 0], a[:, 0] * b[:, 2], out=out[:, 1])
    np.subtract(a[:, 0] * b[:, 1], a[:, 1] * b[:, 0], out=out[:, 2])
    return out


def polygon_sides(verts: np.ndarray) -> np.ndarray:
    """Sides (V, 3) of a convex polygon given by its vertices (V, 2) in pixels, interior negative.

    Side k runs from vertex k to vertex k + 1 ((a, b) unit). Plain Python: V is small.
    """
    pts = verts.tolist()
    n = len(pts)
    cu, cv = sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n
    out = []
    for k in range(n):
        (u0, v0), (u1, v1) = pts[k], pts[(k + 1) % n]
        a, b = v0 - v1, u1 - u0
        norm = math.hypot(a, b) or 1e-300
        a, b = a / norm, b / norm
        c = -(a * u0 + b * v0)
        if a * cu + b * cv + c > 0.0:
            a, b, c = -a, -b, -c
        out.append((a, b, c))
    return np.array(out)
