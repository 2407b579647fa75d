"""Moving-edge sampling: intensity profiles across the edges and the sub-pixel edge in each.

Pixel coordinates follow OpenCV and ROS CameraInfo: the centre of pixel (row i, column j) is
(u, v) = (j, i).

Tracking (:class:`SiteSearch`): each site of an edge is searched along the image row (when the
edge's normal is closer to the u axis) or column through it, at whole pixels, so the profiles of
all the sites of all the edges are one fancy-indexing gather with no interpolation (vpMeSite also
reads whole pixels); the crossing found on that row is a point of the edge. Along the outward
direction the intensity drops (the legs are lighter than what surrounds them), so the signed
difference g_k = I_k - I_(k+1) peaks at the edge with the right polarity; the peak is weighted by a
Gaussian of the distance to the origin line (``search_prior``), so that the edge nearest the
prediction beats a stronger one a few pixels away (an arm's border seen behind the leg). The
sub-pixel position is the centroid of g over a window around the peak, ``window_inner`` px
towards the leg and ``window_outer`` px away from it:

    s_edge = sum_k g_k (s_k + 1/2) / sum_k g_k,

which telescopes into the "area" estimate s_a + sum_k (I_k - I_out) / (I_in - I_out): exact for a
step blurred by any symmetric kernel (anti-aliasing, optics) when the window covers the
transition and the levels are flat at its ends -- unlike a parabola through the peak, biased by up
to 0.15 px for a one-pixel ramp. The window is asymmetric because a leg is a shaded cylinder,
flat only within about a pixel of its silhouette and brighter towards its axis: a wide inner
window pulls the estimate inwards (measured on the renders: a +-2 px window is biased by -0.25 px,
1 px in and 2 px out by -0.05 px on average, in a saw-tooth of the sub-pixel phase).

Rim refinement (``rim_level`` given): with L the leg's grey level at its silhouette (measured per
edge on the previous pass: the median of the samples 0.5-1 px inside the edge), the edge is where
the coverage of the ramp pixels adds up, e = j_in + 1/2 + sum_m (I_m - I_out) / (L - I_out) over
the W = 2 samples after the first whole-leg sample j_in, I_out the mean of the next two. Exact for
an axis-aligned edge with the renderer's anti-aliasing (coverage = clip(1/2 - d, 0, 1), rim flat
over 1 px), whatever the shading further in, and within a few hundredths of a pixel (varying with
the phase) for oblique ones; used only where the outside is flat, the contrast like the edge's and the
edge sharp (a blurred edge keeps the centroid, the formula assuming a one-pixel ramp).

Initialisation (:func:`gather_profiles`): profiles along arbitrary directions with bilinear
interpolation, one ``cv2.remap`` call for all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["EdgeSites", "SiteSearch", "gather_profiles", "in_bounds"]


def gather_profiles(image: np.ndarray, origins: np.ndarray, directions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Intensities at origins + s directions for every offset s: -> (N, K) float32.

    image (H, W) float32; origins (N, 2) [px]; directions (N, 2) unit; offsets (K,) [px].
    Points outside the image read 0 (check them with :func:`in_bounds`).
    """
    o = np.asarray(offsets, dtype=np.float32)
    mx = (origins[:, 0:1] + directions[:, 0:1] * o).astype(np.float32)
    my = (origins[:, 1:2] + directions[:, 1:2] * o).astype(np.float32)
    return cv2.remap(image, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def in_bounds(points: np.ndarray, width: int, height: int, margin: float) -> np.ndarray:
    """(..., 2) points -> (...) bool: at least ``margin`` px inside the pixel-centre box [0, W-1] x [0, H-1]."""
    u, v = points[..., 0], points[..., 1]
    return (u >= margin) & (u <= width - 1 - margin) & (v >= margin) & (v <= height - 1 - margin)


@dataclass(frozen=True, eq=False)
class EdgeSites:
    """Edge points found at E x M sites: points (E, M, 2) [px], contrast (E, M) [grey levels],
    found (E, M) bool (a peak of the right polarity within the search range), inside (E, M) bool
    (the whole profile is inside the image)."""

    points: np.ndarray
    contrast: np.ndarray
    found: np.ndarray
    inside: np.ndarray
    rim_value: np.ndarray | None = None
    rim_ok: np.ndarray | None = None
    sharpness: np.ndarray | None = None


class SiteSearch:
    """Search of E edges x M sites along rows/columns (module docstring); constants built once.

    search: |distance to the origin line| <= search [px] for the peak; window_inner,
    window_outer: centroid window [px, rounded to whole pixels, >= 1]; prior_sigma [px] (0: none).
    """

    # Sharpness (see __call__) above which an edge is a one-pixel ramp: the renders give 0.88-0.97
    # (noise up to 16 grey levels), 0.83-0.86 with a 0.5 px blur, 0.72-0.77 with 0.7 px (where the
    # refinement would be worse than the centroid: 0.09 px against 0.03 px RMS at 0.5 px).
    SHARP = 0.875

    def __init__(self, search: float, window_inner: float, window_outer: float, prior_sigma: float = 0.0) -> None:
        self.search = float(search)
        self.sigma = float(prior_sigma)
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
        self._offs = np.arange(self.refine_window + 3)[None, :]
        self._rows_cache: dict[int, np.ndarray] = {}
        # Differences that can win for some edge direction (|n_along| >= 1/sqrt(2)): the argmax runs there.
        can = self.room & (np.abs(self.kd) <= self.search * np.sqrt(2.0) + 1e-9)
        self.lo, self.hi = int(np.argmax(can)), int(len(can) - np.argmax(can[::-1]))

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
    ) -> EdgeSites:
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
        gw = g_flat[(self._rows(n_sites, K - 1) + kstar[:, None]) + self.window]  # (E M, window)
        found = inside & (gw[:, self.w_in] > 0.0).reshape(E, M)
        gw = np.maximum(gw, 0.0)  # only the right polarity counts
        total = gw @ self._ones_w  # sums of whole grey-level differences: exact in any order
        safe_total = np.where(total > 0.0, total, 1.0)
        cen = (kstar + (gw @ self.window_f) / safe_total).reshape(E, M) + (0.5 - reach)
        # Sharpness of each edge: mean share of the contrast in the largest difference and its larger
        # neighbour (a one-pixel ramp spans at most these two, whatever its phase; a blur spreads it).
        top2 = gw[:, self.w_in] + np.maximum(gw[:, self.w_in - 1], gw[:, self.w_in + 1])
        total = total.reshape(E, M)
        found &= total > 0.0
        share = np.where(found, (top2 / safe_total).reshape(E, M), 0.0)
        sharpness = share.sum(axis=1) / np.maximum(found.sum(axis=1), 1)
        # The first whole-leg sample inside the edge (inside distance >= 1/2 px), then the ramp and
        # the outside: one gather of j_in .. j_in + W + 2 for the rim-level refinement.
        W = self.refine_window
        j_in = np.floor(reach + cen - 0.5 / np.maximum(a, 1e-6)[:, None]).astype(np.int64)
        j_in = np.minimum(np.maximum(j_in, 0), K - W - 3)
        vals = prof.reshape(-1)[(self._rows(n_sites, K) + j_in.reshape(-1, 1)) + self._offs].reshape(E, M, W + 3)
        rim_value = vals[..., 0]
        rim_ok = found & ((cen - (j_in - reach)) * a[:, None] <= 1.0)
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
            cen = np.where(ok, refined, cen)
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
