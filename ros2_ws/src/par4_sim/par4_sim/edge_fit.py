"""Measure where the rendered silhouettes really are (for tests and benchmarks; numpy only).

For each visible edge of an observed leg, the pixels of the anti-aliased band are read back from
the image: a pixel of grey I over background grey I_bg next to a leg of edge grey I_e has coverage
c = (I - I_bg) / (I_e - I_bg), and its centre lies at signed distance 0.5 - c from the silhouette
along the edge normal (the renderer's coverage law, see :mod:`par4_sim.render`). Each such pixel
thus gives one sub-pixel point of the 0.5-level crossing; a total-least-squares line through these
points, re-estimated with its own normal, is compared with model.md's line over the visible
segment. Only the image, the background and the leg grey are used to place the line; the model's
line only selects the pixels near the edge (a band of ``band`` px) and is the reference.

Through a lens (the camera has distortion) the silhouette is curved in the image: each band
pixel's crossing point is found the same way along the local image normal of the edge, taken back
to undistorted pixel coordinates through the lens map, and the line is fitted there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .render import Renderer, RenderResult

__all__ = ["EdgeFit", "fit_rendered_edges"]

# (normal, tangential) offsets [px] of the neighbours checked around each band pixel.
_NEIGHBOURS = [(1.5, 0.0), (2.5, 0.0), (3.5, 0.0), (1.5, -2.0), (1.5, 2.0), (2.5, -3.0), (2.5, 3.0), (-2.0, 0.0)]


@dataclass
class EdgeFit:
    """lines: (4, 2, 3) fitted pixel lines, (a, b) unit, leg interior negative (NaN if not fitted);
    error_px: (4, 2) largest distance [px] from the model's line to the fitted one over the
    trimmed visible segment (NaN if not fitted); samples: (4, 2) number of crossing points kept;
    normal_angle_deg: (4, 2) angle between fitted and model normals [deg]."""

    lines: np.ndarray
    error_px: np.ndarray
    samples: np.ndarray
    normal_angle_deg: np.ndarray


def _tls(points: np.ndarray, pixels: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Total-least-squares line (a, b, c), (a, b) unit, through points (N, 2), oriented so that the
    ``pixels`` (N, 2) with ``inside`` > 0 (coverage above 0.5) are on its negative side."""
    m = points.mean(axis=0)
    q = points - m
    _, vecs = np.linalg.eigh(q.T @ q)
    n = vecs[:, 0]
    if np.sum(inside * ((pixels - m) @ n)) > 0.0:
        n = -n
    return np.array([n[0], n[1], -n @ m])


def fit_rendered_edges(
    image: np.ndarray,
    result: RenderResult,
    renderer: Renderer,
    trim: float = 4.0,
    band: float = 3.0,
    min_samples: int = 20,
    outlier_px: float = 0.03,
    min_span: float = 0.6,
) -> EdgeFit:
    """Fit the rendered silhouette of every visible edge of ``result`` (see the module docstring).

    image: (H, W) uint8 rendered without noise, blur, gain or offset. trim [px]: ignored at each
    end of the visible segment (end caps, joints); band [px]: half-width of the pixel selection.
    Crossing points farther than ``outlier_px`` (or 4 median residuals) from the line are dropped
    (pixels where another solid's anti-aliased border touches the leg's); an edge is fitted only
    if the kept points span ``min_span`` of the trimmed segment.
    """
    frame = _Frame(image.astype(np.float64), renderer)
    crossings = _pinhole_crossings if renderer.lens is None else _lens_crossings
    lines = np.full((4, 2, 3), np.nan)
    err = np.full((4, 2), np.nan)
    count = np.zeros((4, 2), dtype=int)
    angle = np.full((4, 2), np.nan)
    for i in range(4):
        for j in range(2):
            if not result.visible[i, j]:
                continue
            p_n = result.edges_pixel[i, j]
            true = p_n / np.hypot(p_n[0], p_n[1])
            p0, p1 = result.segments[i, j]
            length = float(np.linalg.norm(p1 - p0))
            if length <= 2.0 * trim + 5.0:
                continue
            seg = _Segment(true, p0, p1, length, (p1 - p0) / length, trim, band)
            found = crossings(frame, seg, min_samples, outlier_px)
            if found is None:
                continue
            line, cross = found
            along = (cross - p0) @ seg.t_hat
            if len(cross) < min_samples or np.ptp(along) < min_span * (length - 2.0 * trim):
                continue
            lines[i, j] = line
            count[i, j] = len(cross)
            ends = np.stack((p0 + trim * seg.t_hat, p1 - trim * seg.t_hat))
            ends -= (ends @ true[:2] + true[2])[:, None] * true[:2]  # on the model's line
            err[i, j] = float(np.max(np.abs(ends @ line[:2] + line[2])))
            angle[i, j] = float(np.degrees(np.arccos(np.clip(line[:2] @ true[:2], -1.0, 1.0))))
    return EdgeFit(lines=lines, error_px=err, samples=count, normal_angle_deg=angle)


@dataclass
class _Frame:
    """The image as float64 and what the coverage law needs of the renderer."""

    img: np.ndarray
    renderer: Renderer

    def __post_init__(self) -> None:
        self.bg = self.renderer.background
        self.i_edge = self.renderer.leg_edge_intensity
        self.H, self.W = self.img.shape

    def coverage(self, iu: np.ndarray, iv: np.ndarray) -> np.ndarray:
        bg = self.bg[iv, iu]
        return (self.img[iv, iu] - bg) / (self.i_edge - bg)

    def ramp(self, iu: np.ndarray, iv: np.ndarray, n: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The band pixels (u, v) whose coverage c is on the ramp and whose neighbours, along the
        image normal n ((2,) or (N, 2)), are plain background 1.5 to 3.5 px outside and plain leg 2 px
        inside: no other solid's border runs under the anti-aliased band there."""
        t = np.stack((-n[..., 1], n[..., 0]), axis=-1)
        clean = np.ones(len(iu), dtype=bool)
        for k_n, k_t in _NEIGHBOURS:
            off = k_n * n + k_t * t
            ou = np.clip(np.rint(iu + off[..., 0]), 0, self.W - 1).astype(int)
            ov = np.clip(np.rint(iv + off[..., 1]), 0, self.H - 1).astype(int)
            if k_n > 0:
                clean &= np.abs(self.img[ov, ou] - self.bg[ov, ou]) < 1.5
            else:
                clean &= self.img[ov, ou] >= self.i_edge - 1.0
        return clean & (c > 0.03) & (c < 0.97)


@dataclass
class _Segment:
    """A visible edge: its model line ``true`` (unit normal), ends, length, direction; the trim
    at each end and the half-width of the band [px]."""

    true: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    length: float
    t_hat: np.ndarray
    trim: float
    band: float

    def selected(self, d: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Within ``band`` of the line (signed distances d) and between the trimmed ends."""
        s = (points - self.p0) @ self.t_hat
        return (np.abs(d) < self.band) & (s >= self.trim) & (s <= self.length - self.trim)


def _pinhole_crossings(f: _Frame, seg: _Segment, min_samples: int,
                       outlier_px: float) -> tuple[np.ndarray, np.ndarray] | None:  # fmt: skip
    """The fitted line and the kept 0.5-crossings of one edge of a pinhole image (None: too few)."""
    true, p0, p1, band = seg.true, seg.p0, seg.p1, seg.band
    lo = np.floor(np.minimum(p0, p1) - band - 1).astype(int)
    hi = np.ceil(np.maximum(p0, p1) + band + 1).astype(int)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [f.W - 1, f.H - 1])
    uu, vv = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    pts = np.column_stack((uu.ravel(), vv.ravel())).astype(float)
    pts = pts[seg.selected(pts @ true[:2] + true[2], pts)]
    iu, iv = pts[:, 0].astype(int), pts[:, 1].astype(int)
    c = f.coverage(iu, iv)
    ramp = f.ramp(pts[:, 0], pts[:, 1], true[:2], c)
    if np.count_nonzero(ramp) < min_samples:
        return None
    pts, c = pts[ramp], c[ramp]
    keep = np.ones(len(pts), dtype=bool)
    line = _tls(pts, pts, c - 0.5)
    for _ in range(6):  # move each pixel centre to its 0.5 crossing along the fitted normal
        cross = pts - (0.5 - c)[:, None] * line[:2]
        line = _tls(cross[keep], pts[keep], (c - 0.5)[keep])
        res = np.abs(cross @ line[:2] + line[2])
        keep = res <= max(outlier_px, 4.0 * float(np.median(res[keep])))
    return line, cross[keep]


def _lens_crossings(f: _Frame, seg: _Segment, min_samples: int,
                    outlier_px: float) -> tuple[np.ndarray, np.ndarray] | None:  # fmt: skip
    """:func:`_pinhole_crossings` through the lens: each crossing found along the local image normal,
    taken back to undistorted pixels (see the module docstring)."""
    from .lens import distort_pixels

    lens = f.renderer.lens
    assert lens is not None
    true, p0, p1, band = seg.true, seg.p0, seg.p1, seg.band
    path = distort_pixels(f.renderer.params.camera, p0 + np.linspace(0.0, 1.0, 64)[:, None] * (p1 - p0))
    lo = np.maximum(np.floor(path.min(axis=0) - band - 1).astype(int), 0)
    hi = np.minimum(np.ceil(path.max(axis=0) + band + 1).astype(int), [f.W - 1, f.H - 1])
    vv, uu = np.mgrid[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
    iu, iv = uu.ravel(), vv.ravel()
    P_u = lens.undistorted[iv, iu]  # undistorted positions of the pixel centres
    J = lens.jac.reshape(f.H, f.W, 2, 2)[iv, iu]  # (N, 2, 2) d(undistorted)/d(image)
    g = np.einsum("nki,k->ni", J, true[:2])  # J^T n: gradient of the line function in the image
    scale = np.linalg.norm(g, axis=1)
    n_img = g / scale[:, None]
    sel = seg.selected((P_u @ true[:2] + true[2]) / scale, P_u)
    iu, iv, P_u, J, n_img = iu[sel], iv[sel], P_u[sel], J[sel], n_img[sel]
    c = f.coverage(iu, iv)
    ramp = f.ramp(iu, iv, n_img, c)
    if np.count_nonzero(ramp) < min_samples:
        return None
    c, P_u, J, n_img = c[ramp], P_u[ramp], J[ramp], n_img[ramp]
    # the crossing is (0.5 - c) px inwards along the image normal; J takes that step back through the lens
    cross = P_u - (0.5 - c)[:, None] * np.einsum("nij,nj->ni", J, n_img)
    keep = np.ones(len(cross), dtype=bool)
    for _ in range(6):
        line = _tls(cross[keep], P_u[keep], (c - 0.5)[keep])
        res = np.abs(cross @ line[:2] + line[2])
        keep = res <= max(outlier_px, 4.0 * float(np.median(res[keep])))
    return line, cross[keep]
