"""The compiled tracker (par4_vision.kernels) against a numpy implementation of the same steps.

(About 700 lines: the numpy oracle of every kernel lives here, beside the tests that hold the
kernels to it.)

The numpy site search, line fit and moving-edges pass are kept here as the oracle; ``_NpTracker``
is the library's Tracker (its ``track`` and the logic around the kernels) with each kernel-backed
method replaced by its numpy version, built from the library's plain helpers (``_feet``,
``_width``, ``_pair_angle``, ``line_through``). Checked: the same statuses, valid flags, sample
counts and sample states, lines and residuals equal to rounding (the kernels sum float64 moments
in another order than BLAS), over rendered frames at random poses, along the seed trajectories,
with noise, blur, occlusion, a shifted prediction, a uint16 image and a black frame. The oracle
is of the plain site search and fit (``PLAIN``: ``row_blend`` and ``contrast_ramp`` off); the
blended sites and the contrast ramp are held by test_tracker.py (continuity, accuracy, approach).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from par4_description.geometry import igm
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer, RenderOptions
from par4_sim.scene import Appearance
from par4_vision.config import TrackerConfig
from par4_vision.edges import EdgeSet, EdgeStatus, line_through
from par4_vision.linefit import LineFit, consensus_lines, fit_lines
from par4_vision.prediction import PosePredictor, Prediction, predict_from_joints
from par4_vision.sampling import EdgeSites, SiteSearch
from par4_vision.tracker import (
    SampleState,
    Tracker,
    _feet,
    _pair_angle,
    _Pass,
    _width,
)

TUKEY_C = 4.685
MAD_TO_SIGMA = 1.4826
_ROWS8 = np.arange(8)
_ONES3 = np.ones(3)


def _unit2(lines: np.ndarray) -> np.ndarray:
    """Scale lines (..., 3) so that |(n_x, n_y)| = 1 (zero lines stay zero)."""
    n = np.sqrt(lines[..., 0:1] ** 2 + lines[..., 1:2] ** 2)
    return lines / np.where(n > 0.0, n, 1.0)


TOL = 1e-9  # [px] lines, feet, sample points; residuals [px]


# ---------------------------------------------------------------------------------------------
# The numpy implementation (oracle) of the kernels' steps.
class _NpSiteSearch:
    SHARP = SiteSearch.SHARP

    def __init__(self, search: float, window_inner: float, window_outer: float, prior_sigma: float = 0.0,
                 rim_slope: bool = True) -> None:  # fmt: skip
        self.search = float(search)
        self.sigma = float(prior_sigma)
        self.rim_slope = bool(rim_slope)
        self.w_in = max(1, int(round(window_inner)))
        self.w_out = max(1, int(round(window_outer)))
        # Along a row the distance to the line is |n_u| times the distance along the row, |n_u| >= 1/sqrt(2).
        self.R = int(np.ceil(self.search * np.sqrt(2.0))) + max(self.w_in, self.w_out) + 1
        if self.R > 100:
            raise ValueError(f"SiteSearch: search range {search} px is too large")
        self.k = np.arange(-self.R, self.R + 1)  # (K,) samples, along the outward direction
        self._k32 = self.k.astype(np.int32)
        self.kd = self.k[:-1] + 0.5  # (K-1,) positions of the differences
        j = np.arange(self.k.size - 1)
        self.room = (j >= self.w_in) & (j < self.k.size - 1 - self.w_out)
        self.window = np.arange(-self.w_in, self.w_out + 1)
        self.window_f = self.window.astype(np.float32)
        self._ones_w = np.ones(self.window.size, dtype=np.float32)
        self.refine_window = 2  # samples summed by the rim-level refinement: the ramp (<= 1.42 px) follows j_in
        self._offs = np.arange(self.refine_window + 5)[None, :]
        self._rows_cache: dict[int, np.ndarray] = {}
        # Differences that can win for some edge direction (|n_along| >= 1/sqrt(2)): the argmax runs there.
        can = self.room & (np.abs(self.kd) <= self.search * np.sqrt(2.0) + 1e-9)
        self.lo, self.hi = int(np.argmax(can)), int(len(can) - np.argmax(can[::-1]))

    def _slope_model(self, rim_value, inner, inner2, cen, j_in, a, found, total) -> dict:
        """kernels._shading_slope: {edge: (beta, gamma, dbar)} for the edges with beta > 0."""
        reach, out = float(self.R), {}
        for e in range(cen.shape[0]):
            f_e = found[e]
            n = int(f_e.sum())
            if n < 4:
                continue
            ae = float(a[e])
            lower = (n - 1) // 2
            rise = (inner[e][f_e] - rim_value[e][f_e]).astype(np.float64) / max(ae, 1e-6)
            curv = ((inner2[e][f_e] - inner[e][f_e]) - (inner[e][f_e] - rim_value[e][f_e])).astype(np.float64)
            b = float(np.sort(rise)[lower])
            cm = float(np.sort(total[e][f_e].astype(np.float64))[lower])
            frac = min(max((b / max(cm, 1.0) - 0.15) / 0.15, 0.0), 1.0)
            depth = (cen[e][f_e] - (j_in[e][f_e] - reach)) * ae
            shallow = depth <= float(np.sort(depth)[lower])
            ns, nd = int(shallow.sum()), int((~shallow).sum())
            if frac == 0.0 or ns < 2 or nd < 2:
                continue

            def med(x: np.ndarray) -> float:
                return float(np.sort(x)[(x.size - 1) // 2])

            spread = med(depth[~shallow]) - med(depth[shallow])
            if not spread >= 0.1:
                continue
            growth = (med(rise[~shallow]) - med(rise[shallow])) / spread / b
            frac *= min(max((0.2 - growth) / 0.2, 0.0), 1.0)
            if frac == 0.0:
                continue
            q = min(float(np.sort(curv / max(ae * ae, 1e-6))[lower]), 0.0)
            dbar = float(np.sort((cen[e][f_e] - (j_in[e][f_e] - reach)) * ae)[lower])
            beta = frac * (b - 0.5 * q * ae)
            if beta > 0.0:
                out[e] = (beta, frac * q, dbar)
        return out

    def _sloped(self, model, vals, cen, j_in, a, found, total, sharpness, rim_level) -> dict:
        """Rim refinement of the edges whose leg is shaded towards its silhouette (kernels._sloped_rim),
        site by site in float64: {edge: new centroids (M,)}."""
        reach, W, out = float(self.R), self.refine_window, {}
        for e, (beta, gamma, dbar) in model.items():
            f_e = found[e]
            n = int(f_e.sum())
            level = float(rim_level[e])
            if not sharpness[e] >= self.SHARP or math.isnan(level):
                continue
            ae = float(a[e])
            lower = (n - 1) // 2

            def refine(m: int, dbar: float, e=e, ae=ae, level=level, beta=beta, gamma=gamma) -> float:
                v = [float(x) for x in vals[e, m]]
                i_out = 0.5 * (v[W + 1] + v[W + 2])
                l0 = level - beta * dbar + 0.5 * gamma * dbar * dbar
                c = float(cen[e, m])
                if not (l0 - i_out > 0.25 * float(total[e, m]) and abs(v[W + 1] - v[W + 2]) < 0.1 * (l0 - i_out)):
                    return c
                for _ in range(2):
                    cov = 0.0
                    for i in range(1, W + 1):
                        d = max((c - (j_in[e, m] + i - reach)) * ae, 0.0)
                        span = max(l0 + (beta - gamma * dbar) * d + 0.5 * gamma * d * d - i_out, 1.0)
                        cov += min(max((v[i] - i_out) / span, -0.5), 1.5)
                    c = (j_in[e, m] - reach + 0.5) + cov
                return c

            sites = np.flatnonzero(f_e)
            for _ in range(2):
                dbar = float(np.sort([(refine(m, dbar) - (j_in[e, m] - reach)) * ae for m in sites])[lower])
            new = cen[e].copy()
            for m in sites:
                new[m] = refine(m, dbar)
            out[e] = new
        return out

    def _rows(self, n: int, stride: int = 1) -> np.ndarray:
        """(n, 1) column of stride * arange(n), cached."""
        r = self._rows_cache.get((n, stride))
        if r is None:
            r = self._rows_cache[(n, stride)] = np.arange(n)[:, None] * stride
        return r

    def __call__(
        self,
        flat: np.ndarray,
        width: int,
        height: int,
        lines: np.ndarray,
        sites: np.ndarray,
        rim_level: np.ndarray | None = None,
    ) -> EdgeSites:  # noqa: C901
        """flat: the (H, W) grey image raveled (any real type); lines (E, 3) unit-normal (outward) pixel lines;
        sites (E, M, 2) points on them [px]; rim_level (E,) grey level of each leg at its silhouette
        (NaN: unknown), for the refinement of the module docstring -> :class:`EdgeSites`."""
        n0, n1 = lines[:, 0], lines[:, 1]
        horiz = np.abs(n0) >= np.abs(n1)  # search along the row
        na = np.where(horiz, n0, n1)
        no = np.where(horiz, n1, n0)
        a = np.abs(na)
        sgn = np.where(na >= 0.0, 1.0, -1.0)
        h2 = horiz[:, None]
        sa = np.where(h2, sites[..., 0], sites[..., 1])  # along the search axis
        so = np.where(h2, sites[..., 1], sites[..., 0])  # the row (or column) index
        o = np.rint(so)
        c0 = sa - (no / np.where(a > 0.0, na, 1.0))[:, None] * (o - so)  # origin line on that row
        base = np.rint(c0)
        lim_a = np.where(horiz, width, height)[:, None] - 1.0
        lim_o = np.where(horiz, height, width)[:, None] - 1.0
        reach = float(self.R)
        inside = (base - reach >= 0.0) & (base + reach <= lim_a) & (o >= 0.0) & (o <= lim_o)
        stride_a = np.where(horiz, 1, width)
        stride_o = np.where(horiz, width, 1)
        # Sites outside read a profile around the image centre (ignored): no index can leave the image.
        safe = float((height // 2) * width + width // 2)
        # int32 indices (an image has far fewer than 2^31 pixels): half the memory traffic of int64
        start = np.where(inside, base * stride_a[:, None] + o * stride_o[:, None], safe).astype(np.int32)
        step = (sgn * stride_a).astype(np.int32)
        prof = flat.take(start[..., None] + (step[:, None] * self._k32)[:, None, :]).astype(np.float32)  # (E, M, K)
        g = prof[..., :-1] - prof[..., 1:]  # (E, M, K-1)
        dn = self.kd[None, :] * a[:, None]  # distance of each difference to the origin line [px]
        allowed = self.room[None, :] & (np.abs(dn) <= self.search)
        prior = np.exp(-0.5 * (dn / self.sigma) ** 2) if self.sigma > 0.0 else 1.0
        weight = np.where(allowed, prior, 0.0).astype(np.float32)[:, self.lo : self.hi]
        E, M = o.shape
        K = self.k.size
        n_sites = E * M
        kstar = (g[..., self.lo : self.hi] * weight[:, None, :]).reshape(E * M, -1).argmax(axis=1) + self.lo  # (E M,)
        g_flat = g.reshape(-1)
        row = self._rows(n_sites, K - 1)[:, 0]
        w_all = np.repeat(np.pad(weight, ((0, 0), (self.lo, K - 1 - self.hi))), M, axis=0)  # (E M, K-1)
        for step in (1, -1):  # up the unweighted differences to their local peak
            while True:
                nxt = kstar + step
                ok = (nxt >= self.lo) & (nxt < self.hi)
                nxt_c = np.clip(nxt, self.lo, self.hi - 1)
                up = ok & (w_all[np.arange(n_sites), nxt_c] > 0.0) & (g_flat[row + nxt_c] > g_flat[row + kstar])
                if not up.any():
                    break
                kstar = np.where(up, nxt, kstar)
        gw = g_flat[(self._rows(n_sites, K - 1) + kstar[:, None]) + self.window]  # (E M, window)
        found = inside & (gw[:, self.w_in] > 0.0).reshape(E, M)
        # the window stops where the differences rise again (the next edge)
        wi = self.w_in
        rise_out = np.cumsum(gw[:, wi + 1 :] > gw[:, wi:-1], axis=1) > 0  # (E M, w_out)
        rise_in = np.cumsum(gw[:, :wi][:, ::-1] > gw[:, 1 : wi + 1][:, ::-1], axis=1) > 0  # (E M, w_in), w = 1..
        cut = np.concatenate((rise_in[:, ::-1], np.zeros((n_sites, 1), dtype=bool), rise_out), axis=1)
        g_raw = np.maximum(gw, 0.0)
        gw = np.where(cut, np.float32(0.0), g_raw)  # only the right polarity counts
        total = gw @ self._ones_w  # sums of whole grey-level differences: exact in any order
        safe_total = np.where(total > 0.0, total, 1.0)
        cen = (kstar + (gw @ self.window_f) / safe_total).reshape(E, M) + (0.5 - reach)
        # Sharpness of each edge: mean share of the contrast in the largest difference and its larger
        # neighbour (a one-pixel ramp spans at most these two, whatever its phase; a blur spreads it).
        top2 = g_raw[:, self.w_in] + np.maximum(g_raw[:, self.w_in - 1], g_raw[:, self.w_in + 1])
        total = total.reshape(E, M)
        found &= total > 0.0
        share = np.where(found, (top2 / safe_total).reshape(E, M), 0.0)
        sharpness = share.sum(axis=1) / np.maximum(found.sum(axis=1), 1)
        # The first whole-leg sample inside the edge (inside distance >= 1/2 px), then the ramp and
        # the outside: one gather of j_in .. j_in + W + 2 for the rim-level refinement.
        W = self.refine_window
        j_in = np.floor(reach + cen - 0.5 / np.maximum(a, 1e-6)[:, None]).astype(np.int64)
        j_in = np.minimum(np.maximum(j_in, 2), K - W - 3)
        vals = prof.reshape(-1)[(self._rows(n_sites, K) + j_in.reshape(-1, 1)) + self._offs - 2].reshape(E, M, W + 5)
        inner2, inner, vals = vals[..., 0], vals[..., 1], vals[..., 2:]
        rim_value = vals[..., 0]
        rim_ok = found & ((cen - (j_in - reach)) * a[:, None] <= 1.0)
        model = self._slope_model(rim_value, inner, inner2, cen, j_in, a, found, total) if self.rim_slope else {}
        for e, (beta, _, _) in model.items():  # the shading's rise inside the peak is no blur
            g_in, g_pk, g_out = (g_raw[:, wi + k].reshape(E, M)[e] for k in (-1, 0, 1))
            gi = np.maximum(g_in - np.float32(beta * a[e]), np.float32(0.0))
            tot = total[e] - np.where(~cut[:, wi - 1].reshape(E, M)[e], g_in - gi, np.float32(0.0))
            share[e] = np.where(found[e], (g_pk + np.maximum(gi, g_out)) / np.maximum(tot, np.float32(1e-6)), 0.0)
            sharpness[e] = share[e].sum() / max(int(found[e].sum()), 1)
        if rim_level is not None:
            # Area estimate with the rim level L and the local background I_out (2 samples past the
            # ramp): e = (j_in + 1/2) + sum_m (I_m - I_out) / (L - I_out), m = j_in + 1 .. j_in + W,
            # where the contrast is like the edge's and the outside is flat (not a part behind the leg).
            o1, o2 = vals[..., W + 1], vals[..., W + 2]
            i_out = 0.5 * (o1 + o2)
            span = rim_level[:, None] - i_out
            ok = found & (span > 0.25 * total) & (np.abs(o1 - o2) < 0.1 * span)
            ok &= (sharpness >= self.SHARP)[:, None]  # a one-pixel ramp (no blur), as the formula assumes
            inv_span = 1.0 / np.where(ok, span, 1.0)
            cov = 0.0
            for m in range(1, W + 1):  # coverage of each ramp sample, clipped to [-0.5, 1.5]
                c = (vals[..., m] - i_out) * inv_span
                np.maximum(c, -0.5, out=c)
                np.minimum(c, 1.5, out=c)
                cov = cov + c
            refined = (j_in - reach + 0.5) + cov
            sloped = self._sloped(model, vals, cen, j_in, a, found, total, sharpness, rim_level)
            cen = np.where(ok, refined, cen)
            for e, c_e in sloped.items():
                cen[e] = c_e
        along = base + sgn[:, None] * cen
        pts = np.empty((E, M, 2))
        pts[..., 0] = np.where(h2, along, o)
        pts[..., 1] = np.where(h2, o, along)
        return EdgeSites(
            points=pts,
            contrast=total,
            found=found,
            inside=inside,
            rim_value=rim_value,
            rim_ok=rim_ok,
            sharpness=sharpness,
        )


def _tls(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted TLS from the moments m (E, 6) = sum w (1, x, y, x^2, y^2, x y).

    -> (n (E, 2), offset (E,)): the line n . p = offset through the weighted mean, n the unit minor axis.
    """
    mu = m[:, 1:] * (1.0 / np.maximum(m[:, 0], 1e-300))[:, None]  # (mx, my, <x^2>, <y^2>, <xy>)
    mx, my = mu[:, 0], mu[:, 1]
    sxx_syy = (mu[:, 2] - mu[:, 3]) - mx * mx + my * my
    sxy = mu[:, 4] - mx * my
    ang = 0.5 * np.arctan2(2.0 * sxy, sxx_syy)  # major axis direction
    n = np.empty((m.shape[0], 2))
    np.sin(ang, out=n[:, 0])
    np.negative(n[:, 0], out=n[:, 0])
    np.cos(ang, out=n[:, 1])
    return n, (n * mu[:, :2]).sum(axis=1)


_ROWS: dict[int, np.ndarray] = {}


def _rows(n: int) -> np.ndarray:
    r = _ROWS.get(n)
    if r is None:
        r = _ROWS[n] = np.arange(n)
    return r


_Q = np.array([0.04, 0.18, 0.33, 0.5, 0.67, 0.82, 0.96])
_PAIRS = np.array([(i, j) for i in range(7) for j in range(i + 1, 7) if _Q[j] - _Q[i] >= 0.3])


def _np_consensus_lines(points: np.ndarray, mask: np.ndarray, tol: float = 0.5) -> np.ndarray:
    """A robust first line per edge: the best of a fixed set of candidates, RANSAC-like but deterministic.

    The candidates join kept samples at set ranks along the edge (pairs of ``_Q``, 15 of them); the
    one with the most samples within ``tol`` px wins. Robust to outliers gathered at one end (a
    part seen in front of the leg's end) and to a rotated search origin. points (E, M, 2) ordered
    along each edge, mask (E, M) -> lines (E, 3) with unit normals (zeros with fewer than 2 samples).
    """
    E, M = mask.shape
    n_kept = mask.sum(axis=1)
    order = np.argsort(~mask, axis=1, kind="stable")  # kept samples first, in their order
    ranks = np.minimum((_Q[None, :] * n_kept[:, None]).astype(np.int64), np.maximum(n_kept - 1, 0)[:, None])
    idx = np.take_along_axis(order, ranks, axis=1)  # (E, 7) sample index at each rank
    rows = np.arange(E)[:, None]
    p = points[rows, idx[:, _PAIRS[:, 0]]]  # (E, P, 2)
    q = points[rows, idx[:, _PAIRS[:, 1]]]
    d = q - p
    norm = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    inv = 1.0 / np.where(norm > 0.0, norm, 1.0)
    nx, ny = -d[..., 1] * inv, d[..., 0] * inv  # (E, P)
    c = -(nx * p[..., 0] + ny * p[..., 1])
    r = nx[..., None] * points[:, None, :, 0] + ny[..., None] * points[:, None, :, 1] + c[..., None]  # (E, P, M)
    score = ((np.abs(r) < tol) & mask[:, None, :]).sum(axis=2) - (norm <= 0.0) * M
    best = np.argmax(score, axis=1)
    e = np.arange(E)
    lines = np.stack((nx[e, best], ny[e, best], c[e, best]), axis=1)
    return np.where((n_kept >= 2)[:, None], lines, 0.0)


def _np_fit_lines(
    points: np.ndarray,
    mask: np.ndarray,
    reference: np.ndarray | None = None,
    iterations: int = 3,
    scale_floor: float = 0.15,
    initial: np.ndarray | None = None,
    consensus_above: float | None = None,
    consensus_tol: float = 0.5,
) -> LineFit:
    """Robust TLS line of each edge's samples (Tukey IRLS, see the module docstring).

    points (E, M, 2) [px] (any finite value where ``mask`` is False), mask (E, M) bool;
    reference (E, 2) or (E, 3): if given, each fitted normal is flipped to make a positive dot
    product with reference[:, :2] (keeps the side convention of the predicted edge);
    iterations: IRLS iterations after the initial fit; scale_floor s_min [px];
    initial (E, 3) unit-normal lines: when given (the search origin of each edge), the first robust
    weights come from the samples' distances to it, less their median (a shift of the whole edge
    costs nothing), instead of from a plain least-squares fit -- outliers a few pixels away (the
    border of a part seen behind or in front of the leg) then cannot pull the first fit;
    consensus_above [px]: the edges whose robust scale about ``initial`` exceeds it (a rotated
    origin, outliers near half the samples) start from :func:`consensus_lines` (``consensus_tol``)
    instead; without ``initial``, every edge starts from the consensus when this is given.
    Edges with fewer than 2 samples get a zero line and count 0. The moments are taken about each
    edge's mean sample, so no precision is lost to the size of the image coordinates.
    """
    E, M = mask.shape
    rows = _rows(E)
    points = np.asarray(points, dtype=float)
    n_m = mask.sum(axis=1)
    w = mask.astype(float)
    o = np.matmul(w[:, None, :], points)[:, 0] * (1.0 / np.maximum(n_m, 1))[:, None]  # (E, 2) mean sample
    xy = points - o[:, None, :]
    # feats[:, k] = (1, x, y, x^2, y^2, x y) about the mean: the weighted moments are feats @ w.
    feats = np.empty((E, 6, M))
    feats[:, 0] = 1.0
    feats[:, 1:3] = xy.transpose(0, 2, 1)
    np.square(feats[:, 1:3], out=feats[:, 3:5])
    np.multiply(feats[:, 1], feats[:, 2], out=feats[:, 5])
    mid = np.maximum((n_m - 1) // 2, 0)
    med_first = None
    if initial is None and consensus_above is None:
        n, off = _tls(np.matmul(feats, w[:, :, None])[..., 0])
        r = np.matmul(xy, n[:, :, None])[..., 0] - off[:, None]
    else:
        init = _np_consensus_lines(points, mask, consensus_tol) if initial is None else np.asarray(initial, dtype=float)
        r = np.matmul(points, init[:, :2, None])[..., 0] + init[:, 2:3]
        srt = np.sort(np.where(mask, r, np.inf), axis=1)
        r -= np.where(n_m > 0, srt[rows, mid], 0.0)[:, None]
        if initial is not None and consensus_above is not None:
            srt = np.sort(np.where(mask, np.abs(r), np.inf), axis=1)
            med_first = srt[rows, mid]  # the first IRLS iteration's median |r| unless an edge restarts
            bad = MAD_TO_SIGMA * np.where(n_m > 0, med_first, 0.0) > consensus_above
            if bad.any():
                med_first = None
                b = np.flatnonzero(bad)
                cl = _np_consensus_lines(points[b], mask[b], consensus_tol)
                rb = points[b, :, 0] * cl[:, 0:1] + points[b, :, 1] * cl[:, 1:2] + cl[:, 2:3]
                r[b] = np.where(mask[b], rb, 0.0)
    scale = np.full(E, scale_floor)
    inl = mask
    n_in = n_m
    for it in range(max(iterations, 1) if initial is not None else iterations):
        if it == 0 and med_first is not None:
            med = med_first
        else:
            med = np.sort(np.where(inl, np.abs(r), np.inf), axis=1)[rows, np.maximum((n_in - 1) // 2, 0)]
        scale = np.maximum(MAD_TO_SIGMA * np.where(med < np.inf, med, 0.0), scale_floor)
        z = r * (1.0 / (TUKEY_C * scale))[:, None]
        inl = mask & (np.abs(z) < 1.0)
        n_in = inl.sum(axis=1)
        t = np.where(inl, 1.0 - z * z, 0.0)
        t *= t
        n, off = _tls(np.matmul(feats, t[:, :, None])[..., 0])
        r = np.matmul(xy, n[:, :, None])[..., 0] - off[:, None]
    count = n_in
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        sgn = np.where(n[:, 0] * ref[:, 0] + n[:, 1] * ref[:, 1] < 0.0, -1.0, 1.0)
        n *= sgn[:, None]
        off = off * sgn
        r *= sgn[:, None]
    ok = count >= 2
    lines = np.empty((E, 3))
    lines[:, :2] = n
    lines[:, 2] = -(off + (n * o).sum(axis=1))
    lines[~ok] = 0.0
    r_in = np.where(inl, r, 0.0)
    residual = np.sqrt((r_in * r_in).sum(axis=1) / np.maximum(count, 1))
    return LineFit(lines=lines, inliers=inl, residual=np.where(ok, residual, 0.0), count=count, scale=scale)


class _NpTracker(Tracker):
    """The tracker with the numpy moving-edges pass."""

    def set_config(self, config: TrackerConfig) -> None:
        super().set_config(config)
        self._np_search = _NpSiteSearch(
            config.search_range, config.window_inner, config.window_outer, config.search_prior, config.rim_slope
        )

    def _follow(self, lines, feet, pred, prev_feet, move):
        if move:  # move with the prediction
            feet = feet + (pred.feet - prev_feet)
            lines = line_through(feet[..., 0, :], feet[..., 1, :], lines)
        gap = np.abs((feet @ pred.lines[..., :2, None])[..., 0] + pred.lines[..., 2:3]).reshape(4, 4).max(axis=1)
        return lines, feet, gap

    def _anchor(self, lines, feet, pred):
        if pred is None:
            return feet
        horiz = np.abs(lines[..., 0]) >= np.abs(lines[..., 1])  # (4, 2)
        n0, n1, c = (lines[..., k, None] for k in range(3))
        u, v = pred.feet[..., 0], pred.feet[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            u_on = -(n1 * v + c) / np.where(n0 != 0.0, n0, 1.0)
            v_on = -(n0 * u + c) / np.where(n1 != 0.0, n1, 1.0)
        return np.stack((np.where(horiz[..., None], u_on, u), np.where(horiz[..., None], v, v_on)), axis=-1)

    def _outputs(self, lines, feet, ok, rim_new, residual):
        valid = np.repeat(ok[:, None], 2, axis=1)
        self._lines = np.where(ok[:, None, None], lines, self._lines)
        self._feet = np.where(ok[:, None, None, None], feet, self._feet)
        self._rim = np.where(ok[:, None], np.where(np.isfinite(rim_new), rim_new, self._rim), np.nan)
        p_n = lines / np.maximum(np.sqrt((lines * lines) @ _ONES3), 1e-300)[..., None]
        c_n = p_n @ self.K
        c_n /= np.maximum(np.sqrt((c_n * c_n) @ _ONES3), 1e-300)[..., None]
        v3 = valid[..., None]
        p_n, c_n = np.where(v3, p_n, 0.0), np.where(v3, c_n, 0.0)
        finite = bool(np.isfinite(p_n).all() and np.isfinite(c_n).all() and np.isfinite(residual).all())
        return p_n, c_n, finite

    def _prediction_geometry(self, prediction: Prediction) -> tuple:
        lines = _unit2(np.asarray(prediction.n_pixel, dtype=float))
        ends = np.asarray(prediction.ends, dtype=float)
        finite = np.isfinite(lines.reshape(4, 6)).all(axis=1) & np.isfinite(ends.reshape(4, 4)).all(axis=1)
        if not finite.all():
            lines = np.where(finite[:, None, None], lines, 0.0)
            ends = np.where(finite[:, None, None], ends, 0.0)
        feet = _feet(lines, ends)
        width, _ = _width(lines, feet)
        d = ends[:, 1] - ends[:, 0]
        return lines, ends, feet, width, _pair_angle(lines), np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2), finite

    def _moving_edges(
        self, flat: np.ndarray, lines: np.ndarray, feet: np.ndarray, rim: np.ndarray | None = None,
        from_origin: bool = True,
    ) -> _Pass:
        """One pass over the 4 legs: lines (4, 2, 3), feet (4, 2, 2, 2), rim (8,) levels or None -> E = 8 edges."""
        cfg = self.config
        search = self._np_search
        M, t = int(cfg.samples_per_edge), self._t
        ln = _unit2(lines.reshape(8, 3))
        ft = feet.reshape(8, 2, 2)
        p0 = ft[:, 0]
        sites = p0[:, None, :] + t[None, :, None] * (ft[:, 1] - p0)[:, None, :]  # (E, M, 2)
        found = search(flat, self.width, self.height, ln, sites, rim)
        usable = found.found
        contrast = found.contrast
        srt = np.sort(np.where(usable, contrast, -np.inf), axis=1)  # usable ones last
        nu = usable.sum(axis=1)
        med = srt[_ROWS8, np.maximum(M - 1 - nu // 2, 0)]
        thr = np.maximum(cfg.min_contrast, cfg.relative_contrast * np.where(nu > 0, med, 0.0))
        keep = usable & (contrast >= thr[:, None])
        fit = _np_fit_lines(
            found.points,
            keep,
            reference=ln,
            iterations=int(cfg.irls_iterations),
            scale_floor=cfg.scale_floor,
            initial=ln if from_origin else None,
            consensus_above=cfg.consensus_trigger,
            consensus_tol=cfg.consensus_tolerance,
        )
        new = np.where((fit.count >= 2)[:, None], fit.lines, ln)
        # New feet: the old feet projected on the new line; the sampled extent lies between them.
        d = (new[:, None, :2] * ft).sum(axis=-1) + new[:, None, 2]
        new_feet = ft - d[..., None] * new[:, None, :2]
        f0 = new_feet[:, 0:1]
        seg = f0 + self._t_ends[None, :, None] * (new_feet[:, 1:2] - f0)
        state = samples = None
        if self.diagnostics:
            state = np.where(
                fit.inliers,
                SampleState.KEPT,
                np.where(
                    keep,
                    SampleState.REJECTED,
                    np.where(
                        usable,
                        SampleState.LOW_CONTRAST,
                        np.where(found.inside, SampleState.NO_EDGE, SampleState.OUTSIDE),
                    ),
                ),
            )
            samples = found.points
        # The leg's grey level at its silhouette, for the next pass: median over the kept sites.
        rim_ok = found.rim_ok & fit.inliers
        n_rim = rim_ok.sum(axis=1)
        srt = np.sort(np.where(rim_ok, found.rim_value, np.inf), axis=1)
        rim_level = srt[_ROWS8, np.maximum((n_rim - 1) // 2, 0)]
        rim_level = np.where(n_rim >= max(4, cfg.min_samples // 2), rim_level, np.nan)
        return _Pass(
            lines=new,
            feet=new_feet,
            residual=fit.residual,
            count=fit.count,
            samples=samples,
            state=state,
            segments=seg,
            rim=rim_level,
        )

    def _check_legs(
        self, res: _Pass, exp_width: np.ndarray, exp_angle: np.ndarray, labels: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per-edge then per-leg validity: -> valid (4, 2) bool (same for both edges), status (4, 2).

        labels: also check the label rule (needed after an initialisation; a tracked leg keeps the
        sides of its edges, the fits being oriented by the previous lines)."""
        cfg = self.config
        count = res.count.reshape(4, 2)
        resid = res.residual.reshape(4, 2)
        st = np.where(
            count < cfg.min_samples,
            int(EdgeStatus.TOO_FEW_SAMPLES),
            np.where(resid > cfg.max_residual, int(EdgeStatus.RESIDUAL_TOO_LARGE), int(EdgeStatus.OK)),
        )
        edge_ok = st == int(EdgeStatus.OK)
        both = edge_ok[:, 0] & edge_ok[:, 1]
        lines = res.lines.reshape(4, 2, 3)
        feet = res.feet.reshape(4, 2, 2, 2)
        width, enclosed = _width(lines, feet)
        leg_ok = both & (enclosed > 0.0)
        leg_ok &= np.abs(width - exp_width) <= cfg.width_tolerance * np.maximum(exp_width, 1.0)
        leg_ok &= np.abs(_pair_angle(lines) - exp_angle) <= math.radians(cfg.max_angle_error_deg)
        if labels:
            leg_ok &= self._labels_ok(lines, feet)
        st[both & ~leg_ok] = int(EdgeStatus.INCONSISTENT)
        st[edge_ok & ~both[:, None]] = int(EdgeStatus.OTHER_EDGE_LOST)
        return np.repeat(leg_ok[:, None], 2, axis=1), st

    def _labels_ok(self, lines: np.ndarray, feet: np.ndarray) -> np.ndarray:
        """(4,) the label rule holds: c_n^1 . (a x b) > 0 > c_n^2 . (a x b) (model.md), a, b the axis ends.

        The fits keep each edge's side and the prediction is labelled, so this only fails when an
        edge was lost to a wrong structure; such a leg is reported inconsistent, never relabelled.
        """
        ends = 0.5 * (feet[:, 0] + feet[:, 1])  # (4, 2, 2): axis ends, between the two edges
        h = ends @ np.ascontiguousarray(self.K_inv[:, :2].T) + self.K_inv[:, 2]  # (4, 2, 3) K^-1 (u, v, 1)
        axb = ((h[:, 0] @ _SKEW).reshape(4, 3, 3) @ h[:, 1, :, None])[..., 0]  # (4, 3) a x b
        sgn = ((lines @ self.K) @ axb[:, :, None])[..., 0]  # (4, 2): c_n . (a x b) up to positive scales
        return (sgn[:, 0] > 0.0) & (sgn[:, 1] < 0.0)


# _SKEW[j, 3 i + k] = eps_ijk: (a @ _SKEW).reshape(..., 3, 3) is the cross-product matrix [a]x.
_SKEW = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_j, 3 * _i + _k], _SKEW[_k, 3 * _i + _j] = 1.0, -1.0


# ---------------------------------------------------------------------------------------------
class _Diff:
    """Largest differences seen between the two implementations."""

    def __init__(self) -> None:
        self.max = {}
        self.frames = 0

    def close(self, name: str, a, b, tol: float = TOL) -> None:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        assert a.shape == b.shape, name
        d = float(np.max(np.abs(a - b), initial=0.0))
        self.max[name] = max(self.max.get(name, 0.0), d)
        assert d <= tol, (name, d)

    def same(self, name: str, a, b) -> None:
        assert a is None and b is None or np.array_equal(np.asarray(a), np.asarray(b)), name

    def edges(self, a: EdgeSet, b: EdgeSet) -> None:
        self.frames += 1
        for f in ("valid", "status", "num_samples", "initialised", "sample_state"):
            self.same(f, getattr(a, f), getattr(b, f))
        for f in ("normal_pixel", "normal_camera", "residual", "segments", "samples"):
            if getattr(a, f) is not None or getattr(b, f) is not None:
                self.close(f, getattr(a, f), getattr(b, f))


@pytest.fixture(scope="module")
def diff():
    d = _Diff()
    yield d
    print(f"\nkernels vs numpy over {d.frames} frames, max |difference|:", {k: f"{v:.2e}" for k, v in d.max.items()})


PLAIN = {"row_blend": False, "contrast_ramp": 0.0}  # the steps the numpy oracle implements


def _pair(params, diagnostics=True, config=None):
    config = dataclasses.replace(config if config is not None else TrackerConfig(), **PLAIN)
    K, w, h = params.camera.K, params.camera.width, params.camera.height
    return (
        Tracker(K, w, h, config=config, diagnostics=diagnostics),
        _NpTracker(K, w, h, config=config, diagnostics=diagnostics),
    )


def _both(trackers, diff, image, pred):
    a, b = (t.track(image, pred) for t in trackers)
    diff.edges(a, b)
    for name in ("_rim", "_lines", "_feet", "_tracking"):  # the state carried to the next frame
        x, y = getattr(trackers[0], name), getattr(trackers[1], name)
        assert np.array_equal(np.isnan(x), np.isnan(y)) if x.dtype.kind == "f" else np.array_equal(x, y), name
        if x.dtype.kind == "f":
            diff.close(name, np.nan_to_num(x), np.nan_to_num(y))
    return a


def _occluded(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A grey rectangle somewhere over the image (a part in front of the legs)."""
    out = image.copy()
    h, w = out.shape
    u, v = int(rng.integers(0, w - 80)), int(rng.integers(0, h - 60))
    out[v : v + int(rng.integers(20, 60)), u : u + int(rng.integers(20, 80))] = int(rng.integers(0, 256))
    return out


OPTIONS = [
    RenderOptions(noise_sigma=0.0, seed=3),
    RenderOptions(noise_sigma=8.0, seed=4),
    RenderOptions(noise_sigma=4.0, blur_sigma=0.7, seed=5),
    RenderOptions(noise_sigma=2.0, blur_sigma=0.4, gain=0.8, offset=10.0, distractor=True, seed=6),
]


@pytest.mark.parametrize("k", range(len(OPTIONS)))
def test_random_poses_match_the_numpy_tracker(params, scene, diff, k):
    renderer = Renderer(params, OPTIONS[k])
    rng = np.random.default_rng(10 + k)
    for i, X in enumerate(scene.poses(20, seed=20 + k)):
        q = igm(params.robot, X)
        pred = predict_from_joints(params, q)
        trackers = _pair(params, diagnostics=i % 2 == 0)
        for j in range(4):
            image = renderer.render(q, X, t=0.01 * j).image
            if j == 2 and i % 3 == 0:
                image = _occluded(image, rng)
            _both(trackers, diff, image, pred)


def test_trajectories_match_the_numpy_tracker(params, diff):
    start = np.asarray(params.start_pose, dtype=float)
    for n, name in enumerate(("rotation", "general")):
        goal = np.asarray(params.scenarios[name], dtype=float)
        renderer = Renderer(params, OPTIONS[n % 2 + 1])
        trackers = _pair(params)
        predictor = PosePredictor(params)
        for s in np.linspace(0.0, 1.0, 30):
            X = start + s * (goal - start)
            q = igm(params.robot, X)
            image = renderer.render(q, X).image
            pred = predictor.predict(q)
            if abs(s - 0.5) < 0.02:  # a black frame, then one without prediction
                _both(trackers, diff, np.zeros_like(image), pred)
                _both(trackers, diff, image, None)
            _both(trackers, diff, image, pred)


@pytest.mark.parametrize("shaded", ["no flat rim", "lambert"])
def test_shaded_legs_match_the_numpy_tracker(params, scene, diff, shaded):
    """Legs shaded towards their silhouettes take the sloped rim level (kernels._shading_slope): the
    same there, and the lines differ from those of a flat rim level (the path is taken)."""
    appearance = Appearance(rim=0.0, leg_edge=120.0, leg_amp=100.0) if shaded == "no flat rim" else None
    image_options = ImageOptions(shading=0.6) if shaded == "lambert" else None
    renderer = Renderer(params, RenderOptions(noise_sigma=2.0, seed=8), appearance, image_options)
    flat = Tracker(params.camera.K, params.camera.width, params.camera.height, TrackerConfig(rim_slope=False, **PLAIN))
    moved = 0.0
    for X in scene.poses(6, seed=51):
        q = igm(params.robot, X)
        pred = predict_from_joints(params, q)
        trackers = _pair(params, config=TrackerConfig(rim_slope=True))
        flat.reset()
        for _ in range(3):
            image = renderer.render(q, X).image
            a = _both(trackers, diff, image, pred)
            b = flat.track(image, pred)
        both = a.valid & b.valid
        la, lb = (_unit2(e.normal_pixel[both]) for e in (a, b))
        moved = max(moved, float(np.max(np.abs(la[:, 2] - lb[:, 2]), initial=0.0)))
    assert moved > 0.02


def _shifted(pred: Prediction, shift) -> Prediction:
    lines = pred.n_pixel / np.linalg.norm(pred.n_pixel[..., :2], axis=-1, keepdims=True)
    lines = lines.copy()
    lines[..., 2] -= lines[..., :2] @ np.asarray(shift)
    return dataclasses.replace(pred, n_pixel=lines, ends=pred.ends + np.asarray(shift))


def test_shifted_prediction_uint16_and_float_images_match(params, scene, diff):
    cfg = TrackerConfig(max_prediction_gap=30.0)
    for i, X in enumerate(scene.poses(6, seed=31)):
        f = scene.frame(X, noise=True)
        pred = predict_from_joints(params, f.q)
        trackers = _pair(params, config=cfg)
        _both(trackers, diff, f.res.image, _shifted(pred, (9.0, -6.0 + 3 * i)))  # a calibration error
        _both(trackers, diff, f.res.image.astype(np.uint16) * 256 + 37, pred)  # 16-bit camera
        a = _both(trackers, diff, f.res.image.astype(np.float32) * np.float32(0.75), pred)  # float image
        assert a.valid.any()
        _both(trackers, diff, f.res.image, _shifted(pred, (2.0, 1.5)))  # tracked with a moved prediction


def test_black_frame_and_no_prediction(params, scene, diff):
    trackers = _pair(params)
    f = scene.frame(params.start_pose)
    black = np.zeros_like(f.res.image)
    a = _both(trackers, diff, black, predict_from_joints(params, f.q))
    assert not a.valid.any()
    _both(trackers, diff, f.res.image, None)
    _both(trackers, diff, f.res.image, predict_from_joints(params, f.q))
    _both(trackers, diff, f.res.image, None)


def test_search_and_fit_match_on_their_own(params, scene, diff):
    """SiteSearch, fit_lines and consensus_lines as public functions, on the sites of real edges
    and with every option of fit_lines (no initial, consensus only, iterations 0)."""
    rng = np.random.default_rng(5)
    new, old = SiteSearch(5.0, 1.0, 2.0, 2.5), _NpSiteSearch(5.0, 1.0, 2.0, 2.5)
    for X in scene.poses(8, seed=41):
        f = scene.frame(X, noise=True)
        pred = predict_from_joints(params, f.q)
        lines = pred.n_pixel.reshape(8, 3) / np.linalg.norm(pred.n_pixel.reshape(8, 3)[:, :2], axis=1)[:, None]
        lines[:, 2] += rng.normal(0.0, 1.0, 8)
        ends = np.repeat(pred.ends, 2, axis=0)  # (8, 2, 2)
        feet = ends - ((ends @ lines[:, :2, None])[..., 0] + lines[:, 2:3])[..., None] * lines[:, None, :2]
        t = np.linspace(0.1, 0.9, 64)
        sites = feet[:, :1] + t[None, :, None] * (feet[:, 1:] - feet[:, :1])
        for img in (f.res.image, f.res.image.astype(np.float32)):
            for rim in (None, np.full(8, 170.0), np.full(8, 170.0, dtype=np.float32)):
                a = new(img.reshape(-1), 640, 480, lines, sites, rim)
                b = old(img.reshape(-1), 640, 480, lines, sites, rim)
                for name in ("found", "inside", "rim_ok", "contrast", "rim_value", "sharpness"):
                    diff.same("search." + name, getattr(a, name), getattr(b, name))
                diff.close("search.points", a.points, b.points)
        pts, mask = a.points, a.found & (rng.random(a.found.shape) < 0.9)
        kw_sets = [
            {},
            {"reference": lines, "iterations": 0},
            {"reference": lines, "consensus_above": 0.3},
            {"reference": lines, "initial": lines, "iterations": 2},
            {"reference": lines, "initial": lines, "consensus_above": 0.3, "iterations": 2},
            {"reference": lines, "initial": lines, "consensus_above": 0.0, "iterations": 3, "scale_floor": 0.3},
        ]
        for kw in kw_sets:
            fa, fb = fit_lines(pts, mask, **kw), _np_fit_lines(pts, mask, **kw)
            diff.same("fit.count", fa.count, fb.count)
            diff.same("fit.inliers", fa.inliers, fb.inliers)
            for name in ("lines", "residual", "scale"):
                diff.close("fit." + name, getattr(fa, name), getattr(fb, name))
        diff.close("consensus", consensus_lines(pts, mask), _np_consensus_lines(pts, mask))
