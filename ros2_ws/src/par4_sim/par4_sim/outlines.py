"""The image outlines of the renderer's solids as convex pixel polygons, in numpy (no ROS).

A cylinder seen by a pinhole camera is bounded by its two contour generators ``A + R n^j + s u``
(the tangent planes through the camera centre, model.md "Edges of a leg"): in the image they are
exactly the edge lines ``p_n^j`` of model.md. :func:`par4_description.lines.cylinder_edge_normals` gives their normals
(the renderer uses the compiled form, :func:`par4_sim.sim_kernels.cylinder_outlines`, which follows
the same rule); :func:`polygon_sides` gives the sides of a flat solid's polygon.
"""

from __future__ import annotations

import math

import numpy as np

from par4_description.lines import cylinder_edge_normals

__all__ = ["cylinder_edge_normals", "polygon_sides"]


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
