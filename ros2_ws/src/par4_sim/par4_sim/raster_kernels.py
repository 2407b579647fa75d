"""The renderer's rasterisation as one compiled numba kernel (issue 3: a 500 Hz camera).

``rasterise`` composites convex pixel polygons, in painter's order, onto a uint8 image: for every
image row of a solid, the columns with coverage > 0 and those with coverage 1 follow analytically
from its sides; coverage-1 pixels are shaded, the anti-aliased band between gets the exact
coverage ``clip(0.5 - d, 0, 1)`` (d: largest signed distance of the pixel centre to the sides) and
is blended over what is below. The floating-point operations and their types (float64 geometry,
float32 shading and blending, truncation to uint8 after + 0.5) are those of the numpy version this
replaces, so images are the same to the grey level; no fastmath (it would change the rounding),
``error_model="numpy"`` (IEEE division, as numpy).

Compilation: ``cache=True`` stores the machine code in ``__pycache__`` next to this file, so only
the first process start after a change compiles (about a second or two); later starts load it
(tens of ms). When the package directory is not writable (an installed, read-only package), set
``NUMBA_CACHE_DIR`` to a writable directory, or every process start compiles again.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["rasterise"]

_F32_HALF = np.float32(0.5)


@njit(cache=True, nogil=True, error_model="numpy")
def _shade64(d0: float, d1: float, edge: float, amp: float, rim: float) -> float:
    """Grey level across a cylinder from the signed distances to its two edges [px] (float64).

    Flat (``edge``) within ``rim`` px of either edge, rising smoothly by ``amp`` to the middle.
    """
    r = -max(d0, d1)  # distance to the nearer edge
    half = max((d0 + d1) * -0.5 - rim, 1e-3)
    r = min(max((r - rim) / half, 0.0), 1.0)
    return (2.0 - r) * r * amp + edge


@njit(cache=True, nogil=True, error_model="numpy")
def _shade32(d0: np.float32, d1: np.float32, edge: np.float32, amp: np.float32, rim: np.float32) -> np.float32:
    """``_shade64`` in float32 (the interior pixels)."""
    r = -max(d0, d1)
    half = max((d0 + d1) * np.float32(-0.5) - rim, np.float32(1e-3))
    r = min(max((r - rim) / half, np.float32(0.0)), np.float32(1.0))
    return (np.float32(2.0) - r) * r * amp + edge


@njit(cache=True, nogil=True, error_model="numpy")
def rasterise(img: np.ndarray, lines: np.ndarray, verts: np.ndarray, edge: np.ndarray, amp: np.ndarray,
              order: np.ndarray, rim: float) -> None:  # fmt: skip
    """Draw the solids ``order`` (far first) into ``img`` (H, W) uint8, in place.

    lines (P, K, 3): the sides a u + b v + c (interior negative, (a, b) unit, a != 0: a horizontal
    side has a = +-1e-12, padding sides are far outside); verts (P, V, 2): the vertices [px] (only
    their box is used: rows of the solid, with 3 rows of margin); edge, amp (P,): grey level at the
    edge and extra brightness in the middle (amp = 0: a flat solid). Pixel (r, c) is at (u, v) = (c, r).
    """
    H, W = img.shape
    K = lines.shape[1]
    rim32 = np.float32(rim)
    a = np.empty(K)
    e = np.empty(K)
    for p in order:
        vmin_u, vmin_v, vmax_u, vmax_v = math.inf, math.inf, -math.inf, -math.inf
        for j in range(verts.shape[1]):
            vmin_u = min(vmin_u, verts[p, j, 0])
            vmax_u = max(vmax_u, verts[p, j, 0])
            vmin_v = min(vmin_v, verts[p, j, 1])
            vmax_v = max(vmax_v, verts[p, j, 1])
        if not (vmax_u >= -3.0 and vmin_u <= W + 2.0):
            continue
        r0 = int(min(max(math.floor(vmin_v) - 3.0, 0.0), float(H)))
        r1 = int(min(max(math.ceil(vmax_v) + 3.0, -1.0), H - 1.0))
        g_edge, g_amp = edge[p], amp[p]
        a0_32, a1_32 = np.float32(lines[p, 0, 0]), np.float32(lines[p, 1, 0])
        e32_edge, e32_amp = np.float32(g_edge), np.float32(g_amp)
        for v in range(r0, r1 + 1):
            # columns with every a_k u + e_k < 0.5 (coverage > 0): [lo, hi]; <= -0.5 (coverage 1): [ilo, ihi]
            lo, hi, ilo, ihi = -math.inf, math.inf, -math.inf, math.inf
            for k in range(K):
                a[k] = lines[p, k, 0]
                e[k] = lines[p, k, 1] * v + lines[p, k, 2]
                inv = 1.0 / a[k]
                b0 = (0.5 - e[k]) * inv  # a u + e = tau  <=>  u = (tau - e) / a
                b1 = -1.0 * inv + b0
                if a[k] < 0.0:  # bounds u from below
                    lo, ilo = max(lo, b0), max(ilo, b1)
                else:
                    hi, ihi = min(hi, b0), min(ihi, b1)
            lo_i = int(math.ceil(min(max(lo, -2.0), W + 2.0)))
            hi_i = int(math.floor(min(max(hi, -3.0), W + 1.0)))
            ilo_i = int(math.ceil(min(max(ilo, -2.0), W + 2.0)))
            ihi_i = int(math.floor(min(max(ihi, -3.0), W + 1.0)))
            lo_c, hi_c = max(lo_i, 0), min(hi_i, W - 1)
            inner = ilo_i <= ihi_i
            left_end = min(ilo_i - 1, hi_c) if inner else hi_c
            right_start = max(ihi_i + 1, lo_c) if inner else W
            # coverage 1: shaded in float32, rounded
            if inner:
                e0_32, e1_32 = np.float32(e[0]), np.float32(e[1])
                for u in range(max(ilo_i, 0), min(ihi_i, W - 1) + 1):
                    uf = np.float32(u)
                    g = _shade32(a0_32 * uf + e0_32, a1_32 * uf + e1_32, e32_edge, e32_amp, rim32)
                    img[v, u] = np.uint8(g + _F32_HALF)
            # the anti-aliased band: exact coverage (float64), blended in float32 over what is below
            for run in range(2):
                u_start, u_end = (lo_c, left_end) if run == 0 else (right_start, hi_c)
                for u in range(u_start, u_end + 1):
                    dmax = -math.inf
                    for k in range(K):
                        dmax = max(dmax, a[k] * u + e[k])
                    cov = np.float32(min(max(0.5 - dmax, 0.0), 1.0))
                    g = np.float32(_shade64(a[0] * u + e[0], a[1] * u + e[1], g_edge, g_amp, rim))
                    under = np.float32(img[v, u])
                    under += cov * (g - under) + _F32_HALF
                    img[v, u] = np.uint8(under)
