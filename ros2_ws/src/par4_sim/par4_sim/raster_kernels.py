"""The renderer's rasterisation as one compiled numba kernel (fast enough for a 500 Hz camera).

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

__all__ = ["rasterise", "rasterise_distorted"]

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
def _lambert(d0: float, d1: float, lam: float, light_s: float, light_c: float) -> float:
    """Lambertian factor across a cylinder from the signed distances to its two edges [px].

    x = (d1 - d0) / w in [-1, 1] runs from edge 1 to edge 2 (w = -(d0 + d1), the width); the
    surface normal there is (x, sqrt(1 - x^2)) (across, towards the camera) and the light comes
    from (sin a, cos a): factor (1 - lam) + lam max(0, n . l).
    """
    w = max(-(d0 + d1), 1e-3)
    x = min(max((d1 - d0) / w, -1.0), 1.0)
    c = x * light_s + math.sqrt(max(1.0 - x * x, 0.0)) * light_c
    return (1.0 - lam) + lam * max(c, 0.0)


@njit(cache=True, nogil=True, error_model="numpy")
def rasterise(img: np.ndarray, lines: np.ndarray, verts: np.ndarray, edge: np.ndarray, amp: np.ndarray,
              order: np.ndarray, rim: float, lam: np.ndarray, light_s: float, light_c: float) -> None:  # fmt: skip
    """Draw the solids ``order`` (far first) into ``img`` (H, W) uint8, in place.

    lines (P, K, 3): the sides a u + b v + c (interior negative, (a, b) unit, a != 0: a horizontal
    side has a = +-1e-12, padding sides are far outside); verts (P, V, 2): the vertices [px] (only
    their box is used: rows of the solid, with 3 rows of margin); edge, amp (P,): grey level at the
    edge and extra brightness in the middle (amp = 0: a flat solid); lam (P,): Lambertian shading
    strength (0: none, the grey levels are then untouched), light (sin a, cos a) (``_lambert``).
    Pixel (r, c) is at (u, v) = (c, r).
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
        g_edge, g_amp, g_lam = edge[p], amp[p], lam[p]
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
                if g_lam > 0.0:  # a loop of its own: the plain one below stays simple (vectorised)
                    for u in range(max(ilo_i, 0), min(ihi_i, W - 1) + 1):
                        uf = np.float32(u)
                        g = _shade32(a0_32 * uf + e0_32, a1_32 * uf + e1_32, e32_edge, e32_amp, rim32)
                        g *= np.float32(_lambert(a[0] * u + e[0], a[1] * u + e[1], g_lam, light_s, light_c))
                        img[v, u] = np.uint8(g + _F32_HALF)
                else:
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
                    g64 = _shade64(a[0] * u + e[0], a[1] * u + e[1], g_edge, g_amp, rim)
                    if g_lam > 0.0:
                        g64 *= _lambert(a[0] * u + e[0], a[1] * u + e[1], g_lam, light_s, light_c)
                    g = np.float32(g64)
                    under = np.float32(img[v, u])
                    under += cov * (g - under) + _F32_HALF
                    img[v, u] = np.uint8(under)


_MARGIN = 2.0  # [px] around a solid's outline samples: the anti-aliased band and the bow between samples


@njit(cache=True, nogil=True, error_model="numpy")
def rasterise_distorted(img: np.ndarray, lines: np.ndarray, outline: np.ndarray, edge: np.ndarray, amp: np.ndarray,
                        order: np.ndarray, rim: float, lam: np.ndarray, light_s: float, light_c: float,
                        und: np.ndarray, jac: np.ndarray, smax: float) -> None:  # fmt: skip
    """``rasterise`` through a lens: each pixel samples the scene at its undistorted position.

    lines, edge, amp, order, rim, lam, light as ``rasterise`` (sides in undistorted pixels);
    outline (P, S, 2): points [image px] along each solid's distorted outline, closed, at most a
    few px apart (padding repeats a point; NaN points are skipped); und (H, W, 2) and jac (H, W, 4):
    the undistorted position of each pixel centre and J_g there, smax: the largest singular value of
    J_g over the image (``par4_sim.lens.LensMap``). The
    distance to side k in image px is (a u + b v + c) / |J_g^T (a, b)| at the undistorted (u, v),
    the coverage ``clip(0.5 - max_k d_k, 0, 1)``; shading and blending as ``rasterise``, in float64.
    """
    H, W = img.shape
    K = lines.shape[1]
    S = outline.shape[1]
    lo = np.empty(H)
    hi = np.empty(H)
    d = np.empty(K)
    half_smax = 0.5 * smax
    for p in order:
        lo[:] = math.inf
        hi[:] = -math.inf
        r_first, r_last = H, -1
        for s in range(S):  # per image row, the columns between the outline's extremes (+ margin)
            u0, v0 = outline[p, s, 0], outline[p, s, 1]
            u1, v1 = outline[p, (s + 1) % S, 0], outline[p, (s + 1) % S, 1]
            if not (math.isfinite(u0) and math.isfinite(v0) and math.isfinite(u1) and math.isfinite(v1)):
                continue
            ra = int(max(math.ceil(min(v0, v1) - _MARGIN), 0.0))
            rb = int(min(math.floor(max(v0, v1) + _MARGIN), H - 1.0))
            ulo, uhi = min(u0, u1) - _MARGIN, max(u0, u1) + _MARGIN
            for r in range(ra, rb + 1):
                lo[r] = min(lo[r], ulo)
                hi[r] = max(hi[r], uhi)
            r_first, r_last = min(r_first, ra), max(r_last, rb)
        g_edge, g_amp, g_lam = edge[p], amp[p], lam[p]
        for v in range(r_first, r_last + 1):
            if not (lo[v] <= hi[v]) or hi[v] < 0.0 or lo[v] > W - 1.0:
                continue
            c0 = int(max(math.ceil(lo[v]), 0.0))
            c1 = int(min(math.floor(hi[v]), W - 1.0))
            for u in range(c0, c1 + 1):
                x, y = und[v, u, 0], und[v, u, 1]
                # unscaled distances first: with s_k = |J_g^T (a_k, b_k)| <= s_max, d_u >= s_max / 2 is
                # surely outside and max d_u <= -s_max / 2 surely inside (coverage 1)
                du_max = -math.inf
                for k in range(K):
                    d[k] = lines[p, k, 0] * x + lines[p, k, 1] * y + lines[p, k, 2]
                    du_max = max(du_max, d[k])
                if du_max >= half_smax:
                    continue
                j00, j01, j10, j11 = jac[v, u, 0], jac[v, u, 1], jac[v, u, 2], jac[v, u, 3]
                inner = du_max <= -half_smax
                dmax = -math.inf
                for k in range(2 if inner else K):
                    a, b = lines[p, k, 0], lines[p, k, 1]
                    gx, gy = j00 * a + j10 * b, j01 * a + j11 * b
                    d[k] /= math.sqrt(gx * gx + gy * gy)
                    dmax = max(dmax, d[k])
                if inner:
                    dmax = -math.inf  # coverage 1 (d[0], d[1] scaled for the shading)
                elif dmax >= 0.5:
                    continue
                g = _shade64(d[0], d[1], g_edge, g_amp, rim)
                if g_lam > 0.0:
                    g *= _lambert(d[0], d[1], g_lam, light_s, light_c)
                if dmax <= -0.5:
                    img[v, u] = np.uint8(g + 0.5)
                else:
                    under = float(img[v, u])
                    img[v, u] = np.uint8(under + (0.5 - dmax) * (g - under) + 0.5)


@njit(cache=True, nogil=True, error_model="numpy")
def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True, nogil=True, error_model="numpy")
def _outline_pieces(a_u: float, a_v: float, b_u: float, b_v: float, box: np.ndarray) -> np.ndarray:
    """Parameters 0 = t_0 < ... < t_n = 1 where the side a -> b crosses the lines of ``box``.

    Between two of them the side clamped to the box is a straight piece (clamping a segment is
    linear in t while no coordinate crosses a box limit).
    """
    t = np.empty(6)
    t[0], n = 0.0, 1
    for k in range(4):
        lim = box[k]
        p0, p1 = (a_u, b_u) if k % 2 == 0 else (a_v, b_v)
        if p1 != p0:
            s = (lim - p0) / (p1 - p0)
            if 0.0 < s < 1.0:
                t[n] = s
                n += 1
    t[n] = 1.0
    return np.sort(t[: n + 1])


@njit(cache=True, nogil=True, error_model="numpy")
def _outline_walk(verts: np.ndarray, p: int, box: np.ndarray, cam: np.ndarray, D: np.ndarray, step: float,
                  out: np.ndarray, write: bool) -> int:  # fmt: skip
    """Samples of polygon p's clamped, distorted boundary (written to ``out[p]`` if ``write``): -> count."""
    V = verts.shape[1]
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    k1, k2, p1, p2, k3 = D[0], D[1], D[2], D[3], D[4]
    m = 0
    for k in range(V):
        a_u, a_v = verts[p, k, 0], verts[p, k, 1]
        b_u, b_v = verts[p, (k + 1) % V, 0], verts[p, (k + 1) % V, 1]
        t = _outline_pieces(a_u, a_v, b_u, b_v, box)
        for i in range(len(t) - 1):
            u0 = _clamp(a_u + t[i] * (b_u - a_u), box[0], box[2])
            v0 = _clamp(a_v + t[i] * (b_v - a_v), box[1], box[3])
            u1 = _clamp(a_u + t[i + 1] * (b_u - a_u), box[0], box[2])
            v1 = _clamp(a_v + t[i + 1] * (b_v - a_v), box[1], box[3])
            n = max(int(math.ceil(math.hypot(u1 - u0, v1 - v0) / step)), 1)
            if write:
                for j in range(n):
                    f = j / n
                    x = (u0 + f * (u1 - u0) - cx) / fx
                    y = (v0 + f * (v1 - v0) - cy) / fy
                    r2 = x * x + y * y
                    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
                    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
                    out[p, m + j, 0] = xd * fx + cx
                    out[p, m + j, 1] = yd * fy + cy
            m += n
    return m


@njit(cache=True, nogil=True, error_model="numpy")
def lens_outlines(verts: np.ndarray, box: np.ndarray, cam: np.ndarray, D: np.ndarray, step: float) -> np.ndarray:
    """Distorted outlines of convex pixel polygons, for ``rasterise_distorted``.

    verts (P, V, 2): vertices in undistorted pixels (padding repeats a vertex); box (4,): u_min,
    v_min, u_max, v_max [px] (``LensMap.box``); cam (4,): fx, fy, cx, cy; D (5,): k1 k2 p1 p2 k3;
    step [px]. Each polygon's boundary is clamped to the box (which keeps it a closed curve around
    the part of the polygon in the box, where every image pixel's undistorted position lies),
    sampled every ``step`` px or less, and distorted: -> (P, S, 2) image pixels, padded with the
    first point.
    """
    P = verts.shape[0]
    dummy = np.empty((1, 1, 2))
    counts = np.zeros(P, dtype=np.int64)
    for p in range(P):
        counts[p] = _outline_walk(verts, p, box, cam, D, step, dummy, False)
    out = np.empty((P, max(counts.max(), 1) if P > 0 else 1, 2))
    for p in range(P):
        m = _outline_walk(verts, p, box, cam, D, step, out, True)
        for j in range(m, out.shape[1]):
            out[p, j, 0], out[p, j, 1] = out[p, 0, 0], out[p, 0, 1]
    return out
