"""Moving-edge sampling: intensity profiles across the edges and the sub-pixel edge in each.

Pixel coordinates follow OpenCV and ROS CameraInfo: the centre of pixel (row i, column j) is
(u, v) = (j, i).

Tracking (:class:`SiteSearch`): each site of an edge is searched along the image row (when the
edge's normal is closer to the u axis) or column through it, at whole pixels, with no
interpolation (vpMeSite also reads whole pixels; compiled: :mod:`par4_vision.kernels`); the
crossing found on that row is a point of the edge. Along the outward direction the intensity
drops (the legs are lighter than what surrounds them), so the signed difference
g_k = I_k - I_(k+1) peaks at the edge with the right polarity; the peak is weighted by a Gaussian
of the distance to the origin line (``search_prior``), so that the edge nearest the prediction
beats a stronger one a few pixels away (an arm's border seen behind the leg). The
sub-pixel position is the centroid of g over a window around the peak, ``window_inner`` px
towards the leg and ``window_outer`` px away from it:

    s_edge = sum_k g_k (s_k + 1/2) / sum_k g_k,

which telescopes into the "area" estimate s_a + sum_k (I_k - I_out) / (I_in - I_out): exact for a
step blurred by any symmetric kernel (anti-aliasing, optics) when the window covers the
transition and the levels are flat at its ends -- unlike a parabola through the peak, biased by up
to 0.15 px for a one-pixel ramp. The window is asymmetric because a leg is a shaded cylinder,
flat only within about a pixel of its silhouette and brighter towards its axis: a wide inner
window pulls the estimate inwards (measured on the renders: a +-2 px window is biased by -0.25 px,
1 px in and 2 px out by -0.05 px on average, in a saw-tooth of the sub-pixel phase). The window
stops where the differences rise again on either side: a second edge within two pixels (the
border of the twin leg or an arm behind the leg) is not part of this one's ramp. The peak is the
local maximum of the unweighted differences reached from the prior-weighted one, so the window's
place depends on the image, not on the search origin.

Rim refinement (``rim_level`` given): with L the leg's grey level at its silhouette (measured per
edge on the previous pass: the median of the samples 0.5-1 px inside the edge), the edge is where
the coverage of the ramp pixels adds up, e = j_in + 1/2 + sum_m (I_m - I_out) / (L - I_out) over
the W = 2 samples after the first whole-leg sample j_in, I_out the mean of the next two. Exact for
an axis-aligned edge with the renderer's anti-aliasing (coverage = clip(1/2 - d, 0, 1), rim flat
over 1 px), whatever the shading further in, and within a few hundredths of a pixel (varying with
the phase) for oblique ones; used only where the outside is flat, the contrast like the edge's and the
edge sharp (a blurred edge keeps the centroid, the formula assuming a one-pixel ramp).

Shaded legs (``rim_slope``): a cylinder shaded without a flat rim is darkest at its silhouette and
rises steeply inwards, so the whole-leg sample's level is brighter than the level the anti-aliased
pixel was shaded with, and the area estimate sits inwards (-0.2 px on such renders). Per edge the
rise is measured from the first whole-leg sample and the two inside it (medians over the sites of
the first and second differences: G(d) = L + beta (d - d0) + gamma (d - d0)^2 / 2 at depth d along
the normal, d0 the median depth of that sample); where beta exceeds 0.15 of the edge's contrast
(fully from 0.3; the default renders rise by about 0.1 after their 1 px flat rim) and where the
rise starts at the silhouette (a rise after a flat rim grows with the first sample's depth, a
shading from the silhouette does not: ``kernels.KINK_ONSET``; plain legs with a brighter part behind
them exceed the contrast onset, and are unchanged by this test)
each ramp sample's coverage is taken against G at its centre's depth (the renderer shades an
anti-aliased pixel by the level there), two fixed-point iterations per site, d0 itself from the
refined edges (twice); the sharpness discounts the rise inside the peak. A fit of G to the leg's
profile beyond the blur would be needed for blurred shaded edges (they keep the centroid).

Initialisation (:func:`gather_profiles`): profiles along arbitrary directions with bilinear
interpolation, one ``cv2.remap`` call for all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .kernels import SearchSettings, search_sites

__all__ = ["EdgeSites", "SiteSearch", "gather_profiles", "in_bounds", "rim_args"]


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
    """Search of E edges x M sites along rows/columns (module docstring), compiled
    (:func:`par4_vision.kernels.search_sites`).

    search: |distance to the origin line| <= search [px] for the peak; window_inner,
    window_outer: centroid window [px, rounded to whole pixels, >= 1]; prior_sigma [px] (0: none).
    """

    # Sharpness (see __call__) above which an edge is a one-pixel ramp: the renders give 0.88-0.97
    # (noise up to 16 grey levels), 0.83-0.86 with a 0.5 px blur, 0.72-0.77 with 0.7 px (where the
    # refinement would be worse than the centroid: 0.09 px against 0.03 px RMS at 0.5 px).
    SHARP = 0.875

    def __init__(self, search: float, window_inner: float, window_outer: float, prior_sigma: float = 0.0,
                 rim_slope: bool = True) -> None:  # fmt: skip
        self.search = float(search)
        self.rim_slope = bool(rim_slope)
        self.sigma = float(prior_sigma)
        self.w_in = max(1, int(round(window_inner)))
        self.w_out = max(1, int(round(window_outer)))
        # Along a row the distance to the line is |n_u| times the distance along the row, |n_u| >= 1/sqrt(2).
        self.R = int(np.ceil(self.search * np.sqrt(2.0))) + max(self.w_in, self.w_out) + 1
        if self.R > 100:
            raise ValueError(f"SiteSearch: search range {search} px is too large")
        self.refine_window = 2  # samples summed by the rim-level refinement: the ramp (<= 1.42 px) follows j_in

    def settings(self) -> SearchSettings:
        """The settings as the kernels take them."""
        return SearchSettings(search_range=self.search, search_prior=self.sigma, window_inner=self.w_in,
                              window_outer=self.w_out, profile_reach=self.R, sharpness_threshold=float(self.SHARP),
                              refine_window=self.refine_window, rim_slope=self.rim_slope)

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
        (NaN: unknown), for the refinement of the module docstring -> :class:`EdgeSites`.

        Per site: the profile's differences g_k (float32), the peak of g_k times the prior, the
        centroid and contrast over the window, the sharpness of each edge, then the rim refinement
        (in float32 when ``rim_level`` is float32, else float64, as the numpy expressions would)."""
        flat = np.ascontiguousarray(flat).reshape(-1)
        lines = np.ascontiguousarray(lines, dtype=np.float64)
        sites = np.ascontiguousarray(sites, dtype=np.float64)
        rim, rim_f32 = rim_args(rim_level, lines.shape[0])
        pts, contrast, found, inside, rim_value, rim_ok, sharpness = search_sites(
            flat, int(width), int(height), lines, sites, rim, rim_f32, self.settings()
        )
        return EdgeSites(
            points=pts,
            contrast=contrast,
            found=found,
            inside=inside,
            rim_value=rim_value,
            rim_ok=rim_ok,
            sharpness=sharpness,
        )


def rim_args(rim_level: np.ndarray | None, n: int) -> tuple[np.ndarray, bool]:
    """rim_level (n,) or None -> (float64 levels, NaN where none; True when they were float32)."""
    if rim_level is None:
        return np.full(n, np.nan), False
    r = np.asarray(rim_level)
    return np.ascontiguousarray(r, dtype=np.float64).reshape(n), bool(r.dtype.kind == "f" and r.dtype.itemsize <= 4)
