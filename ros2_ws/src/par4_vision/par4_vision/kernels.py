"""The tracker's per-site edge search and robust line fit as compiled numba kernels.

``search_sites`` is the 1-D moving-edge search of :class:`par4_vision.sampling.SiteSearch`,
``fit_edges`` / ``consensus`` the Tukey-IRLS TLS fit of :mod:`par4_vision.linefit`, and
``moving_edges`` one whole pass of the tracker over its 8 edges (sites, search, contrast
threshold, fit, new feet, rim level) calling the same functions; the Python modules are thin
wrappers around them (their docstrings give the maths). The loops do, site by site, the
floating-point operations of the vectorised numpy oracle of ``test_kernels_oracle``, in the same types
(float32 profiles, differences, centroids and -- when the rim level is float32 -- rim
refinement; float64 geometry and fit) and, where the result depends on it, in the same order
(numpy's pairwise float32 sum for the sharpness). Sums of float64 moments and the float64
``sin``/``cos``/``exp`` may differ from numpy's in the last bits (numpy uses BLAS and SIMD
routines), so lines agree to ~1e-12 px. No fastmath (it would change the rounding),
``error_model="numpy"`` (IEEE division, as numpy).

One module over 400 lines: ``moving_edges`` calls ``search_sites``, ``fit_edges`` and the pass's
other steps, and the leg checks share their helpers; numba compiles and caches them together, and
the oracle test holds them to the numpy rules above as one set.

Compilation: ``cache=True`` stores the machine code in ``__pycache__`` next to this file, so only
the first process start after a change compiles (13-19 s on the 2-core machine; the Tracker
constructor does it, once per process); later starts load it (about 50 ms). When the
package directory is not writable (an installed, read-only package), set ``NUMBA_CACHE_DIR`` to
a writable directory, or every process start compiles again.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .edges import EdgeStatus

__all__ = [
    "SearchSettings",
    "FitSettings",
    "PassSettings",
    "TUKEY_C",
    "MAD_TO_SIGMA",
    "search_sites",
    "fit_edges",
    "consensus",
    "moving_edges",
    "finish_pass",
    "check_legs",
    "predicted_geometry",
    "follow",
    "anchor_feet",
    "outputs",
]

TUKEY_C = 4.685
MAD_TO_SIGMA = 1.4826


class SearchSettings(NamedTuple):
    """The site search's settings (:func:`search_sites`), named as the tracker's parameters
    (:class:`par4_vision.config.TrackerConfig`) or, for those derived from them, as
    :class:`par4_vision.sampling.SiteSearch` computes them. Build it there, with these exact types:
    numba compiles one version per record type."""

    search_range: float  # |distance to the origin line| <= this for the peak [px]
    search_prior: float  # Gaussian weight of the peak around the origin line [px], 0: none
    window_inner: int  # centroid window towards the leg [whole px, >= 1]
    window_outer: int  # and away from it [whole px, >= 1]
    profile_reach: int  # the profile runs over +-profile_reach px along the row or column
    sharpness_threshold: float  # an edge sharper than this is refined with the rim level
    refine_window: int  # samples summed by the rim-level refinement
    rim_slope: bool  # the rim level follows the leg's shading slope towards the silhouette


class FitSettings(NamedTuple):
    """The rest of a pass's settings (:func:`finish_pass`): contrast threshold, robust fit, rim level."""

    min_contrast: float  # [grey levels]
    relative_contrast: float  # x the median contrast of the edge's usable sites
    irls_iterations: int  # Tukey iterations
    scale_floor: float  # lower bound of the robust scale [px]
    consensus_trigger: float  # robust scale of the origin line above which the consensus line starts the fit [px]
    consensus_tolerance: float  # [px]
    min_rim_samples: int  # kept sites needed to measure the rim level (max(4, min_samples // 2))
    contrast_ramp: float  # a site's fit weight rises from 0 at the threshold to 1 at (1 + this) x it (0: none)


class PassSettings(NamedTuple):
    """One moving-edges pass's settings (:func:`moving_edges`)."""

    search: SearchSettings
    fit: FitSettings

# Pairs of ranks (as fractions of the kept samples, in order along the edge) defining the candidate
# lines of the consensus: every pair at least 0.3 apart among 7 evenly spread ranks (15 pairs).
_Q = np.array([0.04, 0.18, 0.33, 0.5, 0.67, 0.82, 0.96])
_PAIRS = np.array([(i, j) for i in range(7) for j in range(i + 1, 7) if _Q[j] - _Q[i] >= 0.3], dtype=np.int64)

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F_HALF = np.float32(0.5)
_F_QUARTER = np.float32(0.25)
_F_TENTH = np.float32(0.1)
_F_MHALF = np.float32(-0.5)
_F_3HALF = np.float32(1.5)

# State of a site (EdgeSet.sample_state; tracker.SampleState)
_KEPT, _OUTSIDE, _NO_EDGE, _LOW_CONTRAST, _REJECTED = 0, 1, 2, 3, 4

_ST_OK = int(EdgeStatus.OK)
_ST_FEW = int(EdgeStatus.TOO_FEW_SAMPLES)
_ST_RESIDUAL = int(EdgeStatus.RESIDUAL_TOO_LARGE)
_ST_INCONSISTENT = int(EdgeStatus.INCONSISTENT)
_ST_OTHER = int(EdgeStatus.OTHER_EDGE_LOST)

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _block_sum_f32(a: np.ndarray, lo: int, n: int) -> np.float32:
    """float32 sum of a[lo:lo + n], n <= 128, in numpy's order (8 accumulators, then the rest)."""
    if n < 8:
        s = _F0
        for i in range(n):
            s += a[lo + i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[lo + i]
        i += 1
    return s


@njit(**_JIT)
def _pairwise_sum_f32(a: np.ndarray, n: int) -> np.float32:
    """float32 sum of a[:n] in numpy's pairwise order (np.add.reduce over a contiguous axis): blocks of
    at most 128, halves (multiples of 8) summed recursively -- here with an explicit stack, as a
    recursive function loaded from numba's cache crashes."""
    if n <= 128:
        return _block_sum_f32(a, 0, n)
    st_lo = np.empty(64, dtype=np.int64)
    st_n = np.empty(64, dtype=np.int64)
    st_half = np.empty(64, dtype=np.int64)
    st_phase = np.zeros(64, dtype=np.int64)
    left = np.empty(64, dtype=np.float32)
    st_lo[0], st_n[0], st_phase[0] = 0, n, 0
    sp = 1
    ret = _F0
    while True:
        i = sp - 1
        nn = st_n[i]
        if nn <= 128 or st_phase[i] == 2:
            r = _block_sum_f32(a, st_lo[i], nn) if nn <= 128 else left[i] + ret
            sp -= 1
            if sp == 0:
                return r
            ret = r
        elif st_phase[i] == 0:  # first half
            h = nn // 2
            h -= h % 8
            st_half[i] = h
            st_phase[i] = 1
            st_lo[sp], st_n[sp], st_phase[sp] = st_lo[i], h, 0
            sp += 1
        else:  # first half done: the second half
            left[i] = ret
            st_phase[i] = 2
            st_lo[sp], st_n[sp], st_phase[sp] = st_lo[i] + st_half[i], nn - st_half[i], 0
            sp += 1


@njit(**_JIT)
def search_sites(flat, width, height, lines, sites, rim, rim_f32, settings):
    """Sub-pixel edge at every site (SiteSearch.__call__); rim (E,) float64, NaN: no refinement;
    rim_f32: the rim levels are float32 (the refinement then runs in float32, as numpy would);
    settings: :class:`SearchSettings`.

    -> points (E, M, 2), contrast (E, M) f32, found, inside (E, M) bool, rim_value (E, M) f32,
    rim_ok (E, M) bool, sharpness (E,).
    """
    search, sigma = settings.search_range, settings.search_prior
    w_in, w_out, R = settings.window_inner, settings.window_outer, settings.profile_reach
    sharp, W = settings.sharpness_threshold, settings.refine_window
    E, M = sites.shape[0], sites.shape[1]
    K = 2 * R + 1
    reach = float(R)
    pts = np.empty((E, M, 2))
    contrast = np.empty((E, M), dtype=np.float32)
    found = np.empty((E, M), dtype=np.bool_)
    inside = np.empty((E, M), dtype=np.bool_)
    rim_value = np.empty((E, M), dtype=np.float32)
    rim_ok = np.empty((E, M), dtype=np.bool_)
    sharpness = np.empty(E)
    prof = np.empty(K, dtype=np.float32)
    g = np.empty(K - 1, dtype=np.float32)
    weight = np.zeros(K - 1, dtype=np.float32)
    cen = np.empty(M)
    base_m = np.empty(M)
    o_m = np.empty(M)
    j_in_m = np.empty(M, dtype=np.int64)
    vals = np.empty((M, W + 3), dtype=np.float32)
    share = np.empty(M, dtype=np.float32)
    inner = np.empty(M, dtype=np.float32)  # the sample inside the first whole-leg one
    inner2 = np.empty(M, dtype=np.float32)  # and the next one
    g3 = np.empty((M, 3), dtype=np.float32)  # the differences at the peak and beside it, >= 0
    has_in = np.empty(M, dtype=np.bool_)  # the centroid window took the inner difference
    buf_q = np.empty(M)
    buf_k = np.empty((4, M))  # the shallow and the deep sites' rises and depths (_shading_slope)
    buf_s = np.empty(M)
    buf_c = np.empty(M)
    buf_d = np.empty(M)
    # Differences that can win for some edge direction (|n_along| >= 1/sqrt(2)): the argmax runs there.
    lim = search * np.sqrt(2.0) + 1e-9
    lo, hi = -1, -1
    for j in range(K - 1):
        if j >= w_in and j < K - 1 - w_out and abs((j - R) + 0.5) <= lim:
            if lo < 0:
                lo = j
            hi = j + 1
    safe = (height // 2) * width + width // 2
    for e in range(E):
        n0, n1 = lines[e, 0], lines[e, 1]
        horiz = abs(n0) >= abs(n1)
        na = n0 if horiz else n1
        no = n1 if horiz else n0
        a = abs(na)
        sgn = 1.0 if na >= 0.0 else -1.0
        slope = no / (na if a > 0.0 else 1.0)
        lim_a = (width if horiz else height) - 1.0
        lim_o = (height if horiz else width) - 1.0
        stride_a = 1 if horiz else width
        stride_o = width if horiz else 1
        step = int(sgn * stride_a)
        for j in range(lo, hi):
            dn = ((j - R) + 0.5) * a
            if j >= w_in and j < K - 1 - w_out and abs(dn) <= search:
                if sigma > 0.0:
                    q = dn / sigma
                    weight[j] = np.float32(math.exp(-0.5 * (q * q)))
                else:
                    weight[j] = _F1
            else:
                weight[j] = _F0
        n_found = 0
        for m in range(M):
            sa = sites[e, m, 0] if horiz else sites[e, m, 1]
            so = sites[e, m, 1] if horiz else sites[e, m, 0]
            o = np.rint(so)
            base = np.rint(sa - slope * (o - so))  # the origin line on that row, rounded
            ins = (base - reach >= 0.0) and (base + reach <= lim_a) and (o >= 0.0) and (o <= lim_o)
            start = int(base * stride_a + o * stride_o) if ins else safe
            for k in range(K):
                prof[k] = np.float32(flat[start + step * (k - R)])
            for j in range(K - 1):
                g[j] = prof[j] - prof[j + 1]
            ks = lo
            best = g[lo] * weight[lo]
            for j in range(lo + 1, hi):
                v = g[j] * weight[j]
                if v > best:
                    best = v
                    ks = j
            # Then up the unweighted differences to their local peak: the prior chooses between
            # separate edges, never the pixel of the peak (else the window would follow the origin).
            while ks + 1 < hi and weight[ks + 1] > _F0 and g[ks + 1] > g[ks]:
                ks += 1
            while ks - 1 >= lo and weight[ks - 1] > _F0 and g[ks - 1] > g[ks]:
                ks -= 1
            fnd = ins and g[ks] > _F0
            # The window stops where the differences rise again: the next edge (a border of a part
            # behind the leg, its twin) is not this edge's ramp.
            a_in = w_in
            for w in range(1, w_in + 1):
                if g[ks - w] > g[ks - w + 1]:
                    a_in = w - 1
                    break
            a_out = w_out
            for w in range(1, w_out + 1):
                if g[ks + w] > g[ks + w - 1]:
                    a_out = w - 1
                    break
            total = _F0
            num = _F0
            for w in range(-a_in, a_out + 1):
                v = max(g[ks + w], _F0)  # only the right polarity counts
                total += v
                num += v * np.float32(w)
            safe_total = total if total > _F0 else _F1
            c = (float(ks) + float(num / safe_total)) + (0.5 - reach)
            top2 = max(g[ks], _F0) + max(max(g[ks - 1], _F0), max(g[ks + 1], _F0))
            fnd = fnd and total > _F0
            share[m] = top2 / safe_total if fnd else _F0
            g3[m, 0] = max(g[ks - 1], _F0)
            g3[m, 1] = max(g[ks], _F0)
            g3[m, 2] = max(g[ks + 1], _F0)
            has_in[m] = a_in >= 1
            n_found += fnd
            ji = int(np.floor(reach + c - 0.5 / max(a, 1e-6)))
            ji = min(max(ji, 2), K - W - 3)
            for i in range(W + 3):
                vals[m, i] = prof[ji + i]
            inner[m] = prof[ji - 1]
            inner2[m] = prof[ji - 2]
            rim_value[e, m] = vals[m, 0]
            rim_ok[e, m] = fnd and (c - (ji - reach)) * a <= 1.0
            contrast[e, m] = total
            found[e, m] = fnd
            inside[e, m] = ins
            cen[m] = c
            base_m[m] = base
            o_m[m] = o
            j_in_m[m] = ji
        beta, gamma, dbar = _shading_slope(found[e], contrast[e], vals[:, 0], inner, inner2, cen, j_in_m, reach, a,
                                           buf_s, buf_c, buf_d, buf_q, buf_k) if settings.rim_slope else (0.0, 0.0, 0.0)
        if beta > 0.0:
            # Sharpness with the shading's rise inside the peak taken out (it is no blur).
            rise = np.float32(beta * a)
            for m in range(M):
                if found[e, m]:
                    gi = max(g3[m, 0] - rise, _F0)
                    total = contrast[e, m] - (g3[m, 0] - gi if has_in[m] else _F0)
                    share[m] = (g3[m, 1] + max(gi, g3[m, 2])) / max(total, np.float32(1e-6))
        sh = float(_pairwise_sum_f32(share, M)) / max(n_found, 1)
        sharpness[e] = sh
        level = rim[e]
        if beta > 0.0 and sh >= sharp and not np.isnan(level):
            # dbar from the refined edges, not the centroids (biased inwards by the shading): a fixed
            # point of the edge's sites together.
            for _ in range(2):
                n = 0
                for m in range(M):
                    if found[e, m]:
                        r = _sloped_rim(vals[m], cen[m], j_in_m[m], reach, a, level, beta, gamma, dbar,
                                        float(contrast[e, m]), W, cen[m])
                        buf_d[n] = (r - (j_in_m[m] - reach)) * a
                        n += 1
                dbar = _kth(buf_d, n, (n - 1) // 2) if n > 0 else dbar
        for m in range(M):
            c = cen[m]
            if beta > 0.0 and found[e, m] and sh >= sharp and not np.isnan(level):
                c = _sloped_rim(vals[m], c, j_in_m[m], reach, a, level, beta, gamma, dbar, float(contrast[e, m]), W, c)
            elif found[e, m] and sh >= sharp and not np.isnan(level):
                o1, o2 = vals[m, W + 1], vals[m, W + 2]
                i_out = _F_HALF * (o1 + o2)
                total = contrast[e, m]
                if rim_f32:
                    span32 = np.float32(level) - i_out
                    if span32 > _F_QUARTER * total and abs(o1 - o2) < _F_TENTH * span32:
                        inv32 = _F1 / span32
                        cov32 = _F0
                        for i in range(1, W + 1):
                            cc = (vals[m, i] - i_out) * inv32
                            cov32 += min(max(cc, _F_MHALF), _F_3HALF)
                        c = (j_in_m[m] - reach + 0.5) + float(cov32)
                else:
                    span = level - float(i_out)
                    if span > float(_F_QUARTER * total) and float(abs(o1 - o2)) < 0.1 * span:
                        inv = 1.0 / span
                        cov = 0.0
                        for i in range(1, W + 1):
                            cc = float(vals[m, i] - i_out) * inv
                            cov += min(max(cc, -0.5), 1.5)
                        c = (j_in_m[m] - reach + 0.5) + cov
            along = base_m[m] + sgn * c
            if horiz:
                pts[e, m, 0] = along
                pts[e, m, 1] = o_m[m]
            else:
                pts[e, m, 0] = o_m[m]
                pts[e, m, 1] = along
    return pts, contrast, found, inside, rim_value, rim_ok, sharpness


# Shading slope (grey levels per px along the normal, over the edge's contrast) from which the rim
# level follows it, in full from twice that: the renderer's plain legs rise by about 0.1 of the
# contrast over the pixel after their 1 px flat rim, shaded cylinders without a flat rim by 0.3-0.6.
SLOPE_ONSET = 0.15
# A rise that starts inside the leg, after a flat rim, is no rise from the silhouette: there the rise
# measured from the first whole-leg sample grows with that sample's depth (the shallower ones still
# take in part of the flat rim), where a shading from the silhouette is concave. Measured as the
# growth of the median rise from the shallower to the deeper half of the sites, per px of their
# median depths, over the rise (16 random poses, sigma 2): the renderer's plain legs +0.11 (10th
# percentile) to +0.5 (median), the legs shaded without a flat rim -0.24 and the Lambertian shading
# -0.63 (medians, at most 0.0). Plain legs with a brighter part behind them have a low edge contrast
# (72-87 grey levels against 120-135), so their rise after the flat rim exceeds SLOPE_ONSET of it:
# without this test the slope moved such edges outwards by up to 0.04 px. The slope follows the rise
# in full up to no growth, not at all from KINK_ONSET per px; at sigma 8 the growth is noisy (-0.5 to
# +0.9, 10th to 90th percentile, on the shaded legs), and the slope then acts on fewer shaded edges.
KINK_ONSET = 0.2
KINK_SPREAD = 0.1  # [px] the shallow and the deep sites' median depths at least this far apart, else no slope


@njit(**_JIT)
def _shading_slope(found, contrast, rim_value, inner, inner2, cen, j_in, reach, a, buf_s, buf_c, buf_d, buf_q,
                   buf_k):  # fmt: skip
    """Per edge, the leg's grey level towards its axis near the silhouette, G(d) = level + beta (d - dbar)
    + gamma (d - dbar)^2 / 2 at depth d [px along the normal], from the medians over the found sites
    of the first and second differences of the first whole-leg sample and the two inside it; dbar the
    median depth of that first sample below the centroids. -> (beta, gamma, dbar), each scaled by
    the onset factor (SLOPE_ONSET) and by the rise's start (KINK_ONSET: the sites at most dbar deep
    against the deeper ones, medians of their rises and depths), all zero for a flat rim; gamma <= 0
    (a concave or straight rise). buf_k (4, M): work space."""
    n = 0
    for m in range(found.shape[0]):
        if found[m]:
            buf_s[n] = float(inner[m] - rim_value[m]) / max(a, 1e-6)
            buf_q[n] = float((inner2[m] - inner[m]) - (inner[m] - rim_value[m])) / max(a * a, 1e-6)
            buf_c[n] = float(contrast[m])
            buf_d[n] = (cen[m] - (j_in[m] - reach)) * a
            n += 1
    if n < 4:
        return 0.0, 0.0, 0.0
    for i in range(n):
        buf_k[0, i] = buf_d[i]
    dbar = _kth(buf_k[0], n, (n - 1) // 2)
    ns, nd = 0, 0
    for i in range(n):  # in site order: rise and depth still paired
        if buf_d[i] <= dbar:
            buf_k[0, ns] = buf_s[i]
            buf_k[1, ns] = buf_d[i]
            ns += 1
        else:
            buf_k[2, nd] = buf_s[i]
            buf_k[3, nd] = buf_d[i]
            nd += 1
    b = _kth(buf_s, n, (n - 1) // 2)
    cm = _kth(buf_c, n, (n - 1) // 2)
    f = min(max((b / max(cm, 1.0) - SLOPE_ONSET) / SLOPE_ONSET, 0.0), 1.0)
    if f == 0.0 or ns < 2 or nd < 2:
        return 0.0, 0.0, 0.0
    spread = _kth(buf_k[3], nd, (nd - 1) // 2) - _kth(buf_k[1], ns, (ns - 1) // 2)
    if not spread >= KINK_SPREAD:
        return 0.0, 0.0, 0.0
    growth = (_kth(buf_k[2], nd, (nd - 1) // 2) - _kth(buf_k[0], ns, (ns - 1) // 2)) / spread / b
    f *= min(max((KINK_ONSET - growth) / KINK_ONSET, 0.0), 1.0)
    if f == 0.0:
        return 0.0, 0.0, 0.0
    q = min(_kth(buf_q, n, (n - 1) // 2), 0.0)  # concave (or straight) towards the axis
    # b is the slope half a sample inside dbar: at dbar it is b - q a / 2
    return f * (b - 0.5 * q * a), f * q, dbar


@njit(**_JIT)
def _sloped_rim(vals, c, ji, reach, a, level, beta, gamma, dbar, total, W, fallback):
    """Rim refinement (search_sites) with the leg's grey level at each ramp sample's centre following
    the shading (_shading_slope's G at max(d, 0), d the sample's depth inside the current estimate
    [px along the normal]: the renderer shades an anti-aliased pixel by the level at its centre), two
    fixed-point iterations from the centroid c; ``fallback`` when the outside is not flat or the
    contrast unlike the edge's (as the flat-rim refinement)."""
    o1, o2 = float(vals[W + 1]), float(vals[W + 2])
    i_out = 0.5 * (o1 + o2)
    l0 = level - beta * dbar + 0.5 * gamma * dbar * dbar
    if not (l0 - i_out > 0.25 * total and abs(o1 - o2) < 0.1 * (l0 - i_out)):
        return fallback
    e = c
    for _ in range(2):
        cov = 0.0
        for i in range(1, W + 1):
            d = max((e - (ji + i - reach)) * a, 0.0)
            span = max(l0 + (beta - gamma * dbar) * d + 0.5 * gamma * d * d - i_out, 1.0)
            cc = (float(vals[i]) - i_out) / span
            cov += min(max(cc, -0.5), 1.5)
        e = (ji - reach + 0.5) + cov
    return e


@njit(**_JIT)
def _median3(a, b, c):
    """The middle one of a, b, c."""
    if a < b:
        return b if b < c else max(a, c)
    return a if a < c else max(b, c)


@njit(**_JIT)
def _kth(buf: np.ndarray, n: int, k: int):
    """The k-th smallest of buf[:n] (0-based; what sorting and indexing would give), by quickselect
    in place (buf[:n] is reordered)."""
    lo, hi = 0, n - 1
    while hi > lo:
        # median-of-three pivot, then Hoare partition
        mid = (lo + hi) // 2
        pivot = _median3(buf[lo], buf[mid], buf[hi])
        i, j = lo, hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return buf[k]
    return buf[k]


@njit(**_JIT)
def _lower_median(buf: np.ndarray, n: int) -> float:
    """Element (n - 1) // 2 of buf[:n] sorted (buf[:n] is reordered); inf when n == 0."""
    if n == 0:
        return np.inf
    return _kth(buf, n, (n - 1) // 2)


@njit(**_JIT)
def _masked_median(values: np.ndarray, mask: np.ndarray, buf: np.ndarray, absolute: bool) -> float:
    """Lower median of values[mask] (of their magnitudes if ``absolute``), buf as scratch; inf if
    the mask is empty."""
    k = 0
    for m in range(mask.shape[0]):
        if mask[m]:
            buf[k] = abs(values[m]) if absolute else values[m]
            k += 1
    return _lower_median(buf, k)


@njit(**_JIT)
def _consensus_edge(pts, mask, tol, order):
    """Consensus line (l0, l1, l2) of one edge (linefit.consensus_lines); zeros with < 2 kept samples."""
    M = mask.shape[0]
    n_kept = 0
    for m in range(M):
        if mask[m]:
            order[n_kept] = m
            n_kept += 1
    if n_kept < 2:
        return 0.0, 0.0, 0.0
    best = -(M + 1)
    b0, b1, b2 = 0.0, 0.0, 0.0
    for p in range(_PAIRS.shape[0]):
        i = order[min(int(_Q[_PAIRS[p, 0]] * n_kept), n_kept - 1)]
        j = order[min(int(_Q[_PAIRS[p, 1]] * n_kept), n_kept - 1)]
        px, py = pts[i, 0], pts[i, 1]
        dx, dy = pts[j, 0] - px, pts[j, 1] - py
        norm = np.sqrt(dx * dx + dy * dy)
        inv = 1.0 / (norm if norm > 0.0 else 1.0)
        nx, ny = -dy * inv, dx * inv
        c = -(nx * px + ny * py)
        score = 0
        for m in range(M):
            if mask[m] and abs(nx * pts[m, 0] + ny * pts[m, 1] + c) < tol:
                score += 1
        if norm <= 0.0:
            score -= M
        if score > best:
            best = score
            b0, b1, b2 = nx, ny, c
    return b0, b1, b2


@njit(**_JIT)
def consensus(points, mask, tol):
    """(E, M, 2), (E, M) bool -> (E, 3) consensus lines (linefit.consensus_lines)."""
    E, M = mask.shape
    out = np.zeros((E, 3))
    order = np.empty(M, dtype=np.int64)
    for e in range(E):
        out[e, 0], out[e, 1], out[e, 2] = _consensus_edge(points[e], mask[e], tol, order)
    return out


@njit(**_JIT)
def _tls(x, y, t):
    """Weighted TLS through the samples (x, y) about their mean, weights t -> (n0, n1, offset)."""
    m0 = m1 = m2 = m3 = m4 = m5 = 0.0
    for k in range(x.shape[0]):
        w = t[k]
        m0 += w
        m1 += w * x[k]
        m2 += w * y[k]
        m3 += w * (x[k] * x[k])
        m4 += w * (y[k] * y[k])
        m5 += w * (x[k] * y[k])
    s = 1.0 / max(m0, 1e-300)
    mx, my = m1 * s, m2 * s
    sxx_syy = (m3 * s - m4 * s) - mx * mx + my * my
    sxy = m5 * s - mx * my
    ang = 0.5 * math.atan2(2.0 * sxy, sxx_syy)  # major axis direction
    n0 = -math.sin(ang)
    n1 = math.cos(ang)
    return n0, n1, n0 * mx + n1 * my


@njit(**_JIT)
def fit_edges(
    points, mask, reference, has_ref, iterations, scale_floor, initial, has_init, use_cons, cons_above, cons_tol,
    prior,
):
    """Robust TLS lines of E edges (linefit.fit_lines); reference, initial: (E, >=2), (E, 3), used
    when has_ref / has_init; use_cons: consensus_above given (value cons_above); prior (E, M): each
    sample's weight in the fit, times its Tukey weight (ones: the plain fit).

    -> lines (E, 3), inliers (E, M) bool, residual (E,), count (E,) int64, scale (E,).
    """
    E, M = mask.shape
    lines = np.zeros((E, 3))
    inliers = np.zeros((E, M), dtype=np.bool_)
    residual = np.zeros(E)
    count = np.zeros(E, dtype=np.int64)
    scales = np.empty(E)
    x = np.empty(M)
    y = np.empty(M)
    r = np.empty(M)
    t = np.empty(M)
    buf = np.empty(M)
    inl = np.empty(M, dtype=np.bool_)
    order = np.empty(M, dtype=np.int64)
    n_iter = max(iterations, 1) if (has_init or use_cons) else iterations
    for e in range(E):
        pe = points[e]
        me = mask[e]
        n0 = n1 = off = 0.0
        n_m = 0
        sx = sy = 0.0
        for m in range(M):
            if me[m]:
                n_m += 1
                sx += pe[m, 0]
                sy += pe[m, 1]
        f = 1.0 / max(n_m, 1)
        ox, oy = sx * f, sy * f  # mean sample: the moments are taken about it
        for m in range(M):
            x[m] = pe[m, 0] - ox
            y[m] = pe[m, 1] - oy
            inl[m] = me[m]
            t[m] = prior[e, m] if me[m] else 0.0
        med_first = -1.0
        if not has_init and not use_cons:
            n0, n1, off = _tls(x, y, t)
            for m in range(M):
                r[m] = (x[m] * n0 + y[m] * n1) - off
        else:
            if has_init:
                l0, l1, l2 = initial[e, 0], initial[e, 1], initial[e, 2]
            else:
                l0, l1, l2 = _consensus_edge(pe, me, cons_tol, order)
            for m in range(M):
                r[m] = (pe[m, 0] * l0 + pe[m, 1] * l1) + l2
            shift = _masked_median(r, me, buf, False) if n_m > 0 else 0.0
            for m in range(M):
                r[m] -= shift
            if has_init and use_cons:
                med_first = _masked_median(r, me, buf, True)
                if MAD_TO_SIGMA * (med_first if n_m > 0 else 0.0) > cons_above:
                    med_first = -1.0  # a rotated origin: start from the consensus line instead
                    c0, c1, c2 = _consensus_edge(pe, me, cons_tol, order)
                    for m in range(M):
                        r[m] = (pe[m, 0] * c0 + pe[m, 1] * c1) + c2 if me[m] else 0.0
        scale = scale_floor
        n_in = n_m
        for it in range(n_iter):
            med = med_first if it == 0 and med_first >= 0.0 else _masked_median(r, inl, buf, True)
            scale = max(MAD_TO_SIGMA * (med if med < np.inf else 0.0), scale_floor)
            inv = 1.0 / (TUKEY_C * scale)
            n_in = 0
            for m in range(M):
                z = r[m] * inv
                ok = me[m] and abs(z) < 1.0
                inl[m] = ok
                if ok:
                    n_in += 1
                    w = 1.0 - z * z
                    t[m] = (w * w) * prior[e, m]
                else:
                    t[m] = 0.0
            n0, n1, off = _tls(x, y, t)
            for m in range(M):
                r[m] = (x[m] * n0 + y[m] * n1) - off
        if has_ref and n0 * reference[e, 0] + n1 * reference[e, 1] < 0.0:
            n0, n1, off = -n0, -n1, -off
        ss = 0.0
        for m in range(M):
            inliers[e, m] = inl[m]
            if inl[m]:
                ss += r[m] * r[m]
        count[e] = n_in
        scales[e] = scale
        if n_in >= 2:
            lines[e, 0], lines[e, 1] = n0, n1
            lines[e, 2] = -(off + (n0 * ox + n1 * oy))
            residual[e] = np.sqrt(ss / max(n_in, 1))
    return lines, inliers, residual, count, scales


@njit(**_JIT)
def finish_pass(
    pts,
    contrast,
    usable,
    inside,
    rim_value,
    rim_ok,
    ln,
    feet,
    t_ends,
    from_origin,
    settings,
    prior,
):
    """The rest of a moving-edges pass after the site search (moving_edges; also called on its own
    with the points undistorted, Tracker._moving_edges with lens distortion): contrast threshold,
    robust fit, new feet, sample states, rim level. pts (E, M, 2) and the search's outputs, ln (E, 3)
    unit origin lines, feet (E, 2, 2), settings: :class:`FitSettings`, prior (E, M) each site's weight
    in the fit (a site of weight 0 is not kept) -> the outputs of moving_edges."""
    min_contrast, relative_contrast = settings.min_contrast, settings.relative_contrast
    min_rim = settings.min_rim_samples
    E, M = usable.shape
    # Contrast threshold: the larger of min_contrast and relative_contrast x the median usable contrast.
    keep = np.empty((E, M), dtype=np.bool_)
    ramp = settings.contrast_ramp
    weight = np.empty((E, M))
    buf = np.empty(M, dtype=np.float32)
    mc = np.float32(min_contrast)
    rc = np.float32(relative_contrast)
    for e in range(E):
        nu = 0
        for m in range(M):
            if usable[e, m]:
                buf[nu] = contrast[e, m]
                nu += 1
        med = _kth(buf, nu, nu - 1 - nu // 2) if nu > 0 else _F0
        thr = max(mc, rc * med)
        for m in range(M):
            keep[e, m] = usable[e, m] and contrast[e, m] >= thr and prior[e, m] > 0.0
        span = ramp * float(thr)
        for m in range(M):
            if span > 0.0:  # a site crossing the threshold enters with weight 0 (continuous in the image)
                x = min(max((float(contrast[e, m]) - float(thr)) / span, 0.0), 1.0)
                weight[e, m] = prior[e, m] * (x * x * (3.0 - 2.0 * x))
            else:
                weight[e, m] = prior[e, m]
    fl, inl, residual, count, _scale = fit_edges(
        pts, keep, ln, True, settings.irls_iterations, settings.scale_floor, ln, from_origin, True,
        settings.consensus_trigger, settings.consensus_tolerance, weight,
    )
    new = np.empty((E, 3))
    new_feet = np.empty((E, 2, 2))
    seg = np.empty((E, 2, 2))
    state = np.empty((E, M), dtype=np.int64)
    level = np.empty(E, dtype=np.float32)
    for e in range(E):
        src = fl[e] if count[e] >= 2 else ln[e]
        for i in range(3):
            new[e, i] = src[i]
        # New feet: the old feet projected on the new line; the sampled extent lies between them.
        for j in range(2):
            d = (new[e, 0] * feet[e, j, 0] + new[e, 1] * feet[e, j, 1]) + new[e, 2]
            for i in range(2):
                new_feet[e, j, i] = feet[e, j, i] - d * new[e, i]
        for j in range(2):
            for i in range(2):
                seg[e, j, i] = new_feet[e, 0, i] + t_ends[j] * (new_feet[e, 1, i] - new_feet[e, 0, i])
        n_rim = 0
        for m in range(M):
            if inl[e, m]:
                s = _KEPT
            elif keep[e, m]:
                s = _REJECTED
            elif usable[e, m]:
                s = _LOW_CONTRAST
            elif inside[e, m]:
                s = _NO_EDGE
            else:
                s = _OUTSIDE
            state[e, m] = s
            if rim_ok[e, m] and inl[e, m]:
                buf[n_rim] = rim_value[e, m]
                n_rim += 1
        # The leg's grey level at its silhouette, for the next pass: median over the kept sites.
        if n_rim >= min_rim:
            level[e] = _kth(buf, n_rim, (n_rim - 1) // 2)
        else:
            level[e] = np.float32(np.nan)
    return new, new_feet, residual, count, pts, state, seg, level


@njit(**_JIT)
def moving_edges(
    flat,
    width,
    height,
    lines,
    feet,
    t,
    t_ends,
    rim,
    rim_f32,
    from_origin,
    settings,
    prior,
):
    """One moving-edges pass over E edges (Tracker._moving_edges): lines (E, 3), feet (E, 2, 2),
    t (M,) site fractions, t_ends (2,), rim (E,) (NaN: none), from_origin: the first robust weights
    from the sites' distances to the search origin (else from the consensus line, a function of the
    sites alone), the settings (:class:`PassSettings`) and prior (E, M) the sites' weights in the fit
    (:func:`finish_pass`).

    -> lines (E, 3), feet (E, 2, 2), residual (E,), count (E,), points (E, M, 2), state (E, M),
    segments (E, 2, 2), rim level (E,) f32 (NaN: not measured).
    """
    E = lines.shape[0]
    M = t.shape[0]
    ln = np.empty((E, 3))
    sites = np.empty((E, M, 2))
    for e in range(E):
        nn = np.sqrt(lines[e, 0] * lines[e, 0] + lines[e, 1] * lines[e, 1])
        d = nn if nn > 0.0 else 1.0
        for i in range(3):
            ln[e, i] = lines[e, i] / d
        for m in range(M):
            for i in range(2):
                sites[e, m, i] = feet[e, 0, i] + t[m] * (feet[e, 1, i] - feet[e, 0, i])
    pts, contrast, usable, inside, rim_value, rim_ok, _sh = search_sites(
        flat, width, height, ln, sites, rim, rim_f32, settings.search
    )
    return finish_pass(pts, contrast, usable, inside, rim_value, rim_ok, ln, feet, t_ends, from_origin, settings.fit,
                       prior)


@njit(**_JIT)
def moving_edges_blended(
    flat,
    width,
    height,
    lines,
    feet,
    t,
    t_ends,
    rim,
    rim_f32,
    from_origin,
    settings,
    prior,
):
    """:func:`moving_edges` with every site searched on the two whole rows (columns, for an edge
    searched along columns) that bracket it, the edge point, contrast and rim value interpolated
    linearly between them by the site's fractional row f: (1 - f) x the lower row's + f x the upper
    one's (``tracker.row_blend``). A site found on one row only is not found; its rim sample is either
    row's. The sites stay at
    fractions of the predicted extent, but their points move continuously as the prediction
    moves: a site crossing a row boundary no longer jumps to another sub-pixel phase. Same outputs."""
    E = lines.shape[0]
    M = t.shape[0]
    ln = np.empty((E, 3))
    sites = np.empty((E, 2 * M, 2))
    frac = np.empty((E, M))
    for e in range(E):
        nn = np.sqrt(lines[e, 0] * lines[e, 0] + lines[e, 1] * lines[e, 1])
        d = nn if nn > 0.0 else 1.0
        for i in range(3):
            ln[e, i] = lines[e, i] / d
        horiz = abs(ln[e, 0]) >= abs(ln[e, 1])
        na = ln[e, 0] if horiz else ln[e, 1]
        no = ln[e, 1] if horiz else ln[e, 0]
        slope = no / (na if abs(na) > 0.0 else 1.0)  # along the origin line, d(along) = -slope d(other)
        for m in range(M):
            pu = feet[e, 0, 0] + t[m] * (feet[e, 1, 0] - feet[e, 0, 0])
            pv = feet[e, 0, 1] + t[m] * (feet[e, 1, 1] - feet[e, 0, 1])
            sa = pu if horiz else pv
            so = pv if horiz else pu
            o0 = math.floor(so)
            frac[e, m] = so - o0
            for k in range(2):
                o = o0 + k
                a = sa - slope * (o - so)
                sites[e, 2 * m + k, 0] = a if horiz else o
                sites[e, 2 * m + k, 1] = o if horiz else a
    pts2, c2, fnd2, ins2, rv2, rok2, _sh = search_sites(flat, width, height, ln, sites, rim, rim_f32, settings.search)
    pts = np.empty((E, M, 2))
    contrast = np.empty((E, M), dtype=np.float32)
    usable = np.empty((E, M), dtype=np.bool_)
    inside = np.empty((E, M), dtype=np.bool_)
    rim_value = np.empty((E, M), dtype=np.float32)
    rim_ok = np.empty((E, M), dtype=np.bool_)
    for e in range(E):
        for m in range(M):
            f = frac[e, m]
            i0, i1 = 2 * m, 2 * m + 1
            for i in range(2):
                pts[e, m, i] = (1.0 - f) * pts2[e, i0, i] + f * pts2[e, i1, i]
            f32 = np.float32(f)
            contrast[e, m] = (_F1 - f32) * c2[e, i0] + f32 * c2[e, i1]
            usable[e, m] = fnd2[e, i0] and fnd2[e, i1]
            inside[e, m] = ins2[e, i0] and ins2[e, i1]
            # The rim level is a median over the sites of whole-pixel samples (not a position):
            # either row's sample measures it.
            if rok2[e, i0] and rok2[e, i1]:
                rim_value[e, m] = (_F1 - f32) * rv2[e, i0] + f32 * rv2[e, i1]
            else:
                rim_value[e, m] = rv2[e, i0] if rok2[e, i0] else rv2[e, i1]
            rim_ok[e, m] = rok2[e, i0] or rok2[e, i1]
    return finish_pass(pts, contrast, usable, inside, rim_value, rim_ok, ln, feet, t_ends, from_origin, settings.fit,
                       prior)


@njit(**_JIT)
def _width_leg(lines, feet, i):
    """Leg i's (width, enclosed) [px] (tracker._width): each edge's line at the other's middle."""
    d0 = d1 = 0.0
    for j in range(2):
        k = 1 - j
        mx = 0.5 * (feet[i, k, 0, 0] + feet[i, k, 1, 0])
        my = 0.5 * (feet[i, k, 0, 1] + feet[i, k, 1, 1])
        d = (lines[i, j, 0] * mx + lines[i, j, 1] * my) + lines[i, j, 2]
        if j == 0:
            d0 = d
        else:
            d1 = d
    return -0.5 * (d0 + d1), -max(d0, d1)


@njit(**_JIT)
def _pair_angle_leg(lines, i):
    """Signed angle from edge 1's normal to minus edge 2's normal [rad] (tracker._pair_angle)."""
    a0, a1, b0, b1 = lines[i, 0, 0], lines[i, 0, 1], lines[i, 1, 0], lines[i, 1, 1]
    return math.atan2(-(a0 * b1 - a1 * b0), -(a0 * b0 + a1 * b1))


@njit(**_JIT)
def check_legs(
    count,
    residual,
    lines,
    feet,
    exp_width,
    exp_angle,
    labels,
    K,
    K_inv,
    min_samples,
    max_residual,
    width_tolerance,
    max_angle,
):
    """Per-edge then per-leg validity (Tracker._check_legs): count, residual (L, 2), lines (L, 2, 3),
    feet (L, 2, 2, 2), expected width [px] and angle [rad] (L,), labels: check the label rule.

    -> leg_ok (L,) bool, status (L, 2) int64.
    """
    L = count.shape[0]
    ok = np.zeros(L, dtype=np.bool_)
    st = np.empty((L, 2), dtype=np.int64)
    for i in range(L):
        for j in range(2):
            if count[i, j] < min_samples:
                st[i, j] = _ST_FEW
            elif residual[i, j] > max_residual:
                st[i, j] = _ST_RESIDUAL
            else:
                st[i, j] = _ST_OK
        both = st[i, 0] == _ST_OK and st[i, 1] == _ST_OK
        width, enclosed = _width_leg(lines, feet, i)
        angle = _pair_angle_leg(lines, i)
        leg = both and enclosed > 0.0
        leg = leg and abs(width - exp_width[i]) <= width_tolerance * max(exp_width[i], 1.0)
        leg = leg and abs(angle - exp_angle[i]) <= max_angle
        if labels and leg:
            # Label rule c_n^1 . (a x b) > 0 > c_n^2 . (a x b), a, b the normalised axis ends
            # (between the two edges' feet), c_n up to a positive scale: K^T p_n.
            h = np.empty((2, 3))
            for e in range(2):
                u = 0.5 * (feet[i, 0, e, 0] + feet[i, 1, e, 0])
                v = 0.5 * (feet[i, 0, e, 1] + feet[i, 1, e, 1])
                for c in range(3):
                    h[e, c] = (u * K_inv[c, 0] + v * K_inv[c, 1]) + K_inv[c, 2]
            x0 = h[0, 1] * h[1, 2] - h[0, 2] * h[1, 1]
            x1 = h[0, 2] * h[1, 0] - h[0, 0] * h[1, 2]
            x2 = h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
            sg = np.empty(2)
            for j in range(2):
                c0 = lines[i, j, 0] * K[0, 0] + lines[i, j, 1] * K[1, 0] + lines[i, j, 2] * K[2, 0]
                c1 = lines[i, j, 0] * K[0, 1] + lines[i, j, 1] * K[1, 1] + lines[i, j, 2] * K[2, 1]
                c2 = lines[i, j, 0] * K[0, 2] + lines[i, j, 1] * K[1, 2] + lines[i, j, 2] * K[2, 2]
                sg[j] = c0 * x0 + c1 * x1 + c2 * x2
            leg = sg[0] > 0.0 and sg[1] < 0.0
        ok[i] = leg
        if both and not leg:
            st[i, 0] = st[i, 1] = _ST_INCONSISTENT
        elif not both:
            for j in range(2):
                if st[i, j] == _ST_OK:
                    st[i, j] = _ST_OTHER
    return ok, st


@njit(**_JIT)
def predicted_geometry(n_pixel, ends_in):
    """What the tracker uses of a prediction (Tracker._predicted): n_pixel (L, 2, 3), ends (L, 2, 2)
    -> unit lines, ends (both zero for a leg with a non-finite value), feet (L, 2, 2, 2),
    width, angle, axis length (L,), finite (L,) bool."""
    L = n_pixel.shape[0]
    lines = np.empty((L, 2, 3))
    ends = np.empty((L, 2, 2))
    feet = np.empty((L, 2, 2, 2))
    width = np.empty(L)
    angle = np.empty(L)
    length = np.empty(L)
    finite = np.empty(L, dtype=np.bool_)
    for i in range(L):
        fin = True
        for j in range(2):
            nn = np.sqrt(n_pixel[i, j, 0] * n_pixel[i, j, 0] + n_pixel[i, j, 1] * n_pixel[i, j, 1])
            d = nn if nn > 0.0 else 1.0
            for c in range(3):
                lines[i, j, c] = n_pixel[i, j, c] / d
                fin = fin and np.isfinite(lines[i, j, c])
            for c in range(2):
                ends[i, j, c] = ends_in[i, j, c]
                fin = fin and np.isfinite(ends_in[i, j, c])
        if not fin:
            lines[i] = 0.0
            ends[i] = 0.0
        finite[i] = fin
        for j in range(2):  # feet of the axis ends on each edge
            for e in range(2):
                d = (lines[i, j, 0] * ends[i, e, 0] + lines[i, j, 1] * ends[i, e, 1]) + lines[i, j, 2]
                for c in range(2):
                    feet[i, j, e, c] = ends[i, e, c] - d * lines[i, j, c]
        width[i] = _width_leg(lines, feet, i)[0]
        angle[i] = _pair_angle_leg(lines, i)
        dx, dy = ends[i, 1, 0] - ends[i, 0, 0], ends[i, 1, 1] - ends[i, 0, 1]
        length[i] = np.sqrt(dx * dx + dy * dy)
    return lines, ends, feet, width, angle, length, finite


@njit(**_JIT)
def follow(lines_in, feet_in, pred_lines, pred_feet, prev_feet, move):
    """Search origin of each edge (Tracker.track, step 1): with ``move``, the feet moved by the change
    of the prediction's feet (pred_feet - prev_feet) and the lines through them (edges.line_through,
    the normal on the side of the old line); -> lines (L, 2, 3), feet (L, 2, 2, 2), gap (L,): the
    largest distance of a leg's feet from the predicted lines [px]."""
    L = lines_in.shape[0]
    lines = lines_in.copy()
    feet = feet_in.copy()
    gap = np.zeros(L)
    for i in range(L):
        for j in range(2):
            if move:
                for e in range(2):
                    for c in range(2):
                        feet[i, j, e, c] = feet_in[i, j, e, c] + (pred_feet[i, j, e, c] - prev_feet[i, j, e, c])
                nx = -(feet[i, j, 1, 1] - feet[i, j, 0, 1])
                ny = feet[i, j, 1, 0] - feet[i, j, 0, 0]
                norm = np.sqrt(nx * nx + ny * ny)
                f = -1.0 if nx * lines_in[i, j, 0] + ny * lines_in[i, j, 1] < 0.0 else 1.0
                f /= norm if norm > 0.0 else 1.0
                nx *= f
                ny *= f
                lines[i, j, 0], lines[i, j, 1] = nx, ny
                lines[i, j, 2] = -(nx * feet[i, j, 0, 0] + ny * feet[i, j, 0, 1])
            for e in range(2):
                pl = pred_lines[i, j]
                d = abs((feet[i, j, e, 0] * pl[0] + feet[i, j, e, 1] * pl[1]) + pl[2])
                if (j == 0 and e == 0) or (not np.isnan(gap[i]) and (d > gap[i] or np.isnan(d))):
                    gap[i] = d  # the largest, NaN if any is (as numpy's max)
    return lines, feet, gap


@njit(**_JIT)
def anchor_feet(lines, pred_feet):
    """Feet of each edge on its search-origin line placed from the prediction (Tracker._anchor):
    lines (L, 2, 3) unit 2-D normals, pred_feet (L, 2, 2, 2) -> (L, 2, 2, 2), each predicted foot
    moved along the search direction of its edge (the pixel row when |n_u| >= |n_v|, as
    search_sites, else the column) onto the line. The sites' rows (columns) then come from the
    prediction alone, not from where earlier frames left the feet."""
    L = lines.shape[0]
    feet = np.empty((L, 2, 2, 2))
    for i in range(L):
        for j in range(2):
            n0, n1, c = lines[i, j, 0], lines[i, j, 1], lines[i, j, 2]
            horiz = abs(n0) >= abs(n1)
            for e in range(2):
                u, v = pred_feet[i, j, e, 0], pred_feet[i, j, e, 1]
                if horiz:
                    u = -(n1 * v + c) / (n0 if n0 != 0.0 else 1.0)
                else:
                    v = -(n0 * u + c) / (n1 if n1 != 0.0 else 1.0)
                feet[i, j, e, 0], feet[i, j, e, 1] = u, v
    return feet


@njit(**_JIT)
def outputs(lines, feet, ok, rim_new, old_lines, old_feet, old_rim, residual, K):
    """End of Tracker.track for L legs: the published normals of the legs ``ok`` (unit p_n and
    c_n = K^T p_n / |K^T p_n|, seed eq. 2; zeros elsewhere) and the state kept for the next frame
    (lines, feet where ok; rim levels where ok and measured, the previous ones where ok and not
    measured, NaN elsewhere). -> p_n, c_n (L, 2, 3), lines, feet, rim (L, 2), finite: every
    published number (normals, residuals) is finite."""
    L = lines.shape[0]
    p_n = np.zeros((L, 2, 3))
    c_n = np.zeros((L, 2, 3))
    new_lines = old_lines.copy()
    new_feet = old_feet.copy()
    rim = np.empty((L, 2))
    finite = True
    for i in range(L):
        for j in range(2):
            finite = finite and np.isfinite(residual[i, j])
            if not ok[i]:
                rim[i, j] = np.nan
                continue
            new_lines[i, j] = lines[i, j]
            new_feet[i, j] = feet[i, j]
            r = rim_new[i, j]
            rim[i, j] = r if np.isfinite(r) else old_rim[i, j]
            l0, l1, l2 = lines[i, j, 0], lines[i, j, 1], lines[i, j, 2]
            n = max(np.sqrt(l0 * l0 + l1 * l1 + l2 * l2), 1e-300)
            p0, p1, p2 = l0 / n, l1 / n, l2 / n
            c0 = p0 * K[0, 0] + p1 * K[1, 0] + p2 * K[2, 0]
            c1 = p0 * K[0, 1] + p1 * K[1, 1] + p2 * K[2, 1]
            c2 = p0 * K[0, 2] + p1 * K[1, 2] + p2 * K[2, 2]
            cn = max(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-300)
            p_n[i, j, 0], p_n[i, j, 1], p_n[i, j, 2] = p0, p1, p2
            c_n[i, j, 0], c_n[i, j, 1], c_n[i, j, 2] = c0 / cn, c1 / cn, c2 / cn
            for c in range(3):
                finite = finite and np.isfinite(p_n[i, j, c]) and np.isfinite(c_n[i, j, c])
    return p_n, c_n, new_lines, new_feet, rim, finite
