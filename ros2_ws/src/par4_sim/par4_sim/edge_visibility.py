"""Which parts of the observed legs' edges a rendered frame shows (numpy; no ROS).

The ground truth of a frame (``RenderResult.segments``, ``.visible_fraction``): each of the 8 edges
of the observed legs i1, a segment in undistorted pixels between the projected ends of its contour
generator, is clipped to the image (pixel centres; through the lens when there is one), then loses
every piece inside the outline of a solid drawn after its leg and every piece the occluder of the
image options covers.
"""

from __future__ import annotations

import numpy as np

from par4_description.params import CameraParams

from .image_options import ImageOptions, occluder_distance
from .lens import distort_pixels

__all__ = ["edge_visibility", "clip_segments", "subtract_interval"]


def edge_visibility(camera: CameraParams, lens: bool, image: ImageOptions, prims: dict, rank: np.ndarray,
                    legs: dict) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Visible pieces of the 8 edges of the observed legs: -> segments (4, 2, 2, 2), fraction (4, 2).

    ``prims``, ``legs``: the renderer's primitives (``lines`` (P, K, 3), ``tag`` (P,): 1..8 for the
    legs i1) and observed-leg data (``corners`` (4, 4, 2), ``ok`` (4,)); rank (P,): the drawing
    position of each primitive (later is over); ``lens``: whether the camera has distortion.
    """
    W, H = int(camera.width), int(camera.height)
    segments = np.full((4, 2, 2, 2), np.nan)
    fraction = np.zeros((4, 2))
    c = legs["corners"]  # (4, 4, 2): a1, b1, b2, a2
    p0 = np.stack((c[:, 0], c[:, 3]), axis=1).reshape(8, 2)
    p1 = np.stack((c[:, 1], c[:, 2]), axis=1).reshape(8, 2)
    ok = np.repeat(legs["ok"], 2) & np.all(np.isfinite(p0) & np.isfinite(p1), axis=1)
    p0, p1 = np.where(ok[:, None], p0, 0.0), np.where(ok[:, None], p1, 1.0)
    image_sides = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, -(W - 1.0)], [0.0, -1.0, 0.0], [0.0, 1.0, -(H - 1.0)]])
    if not lens:
        s0, s1 = clip_segments(image_sides[None], p0, p1)  # (8, 1)
    else:
        s0, s1 = _image_intervals(camera, p0, p1)
    o0, o1 = clip_segments(prims["lines"], p0, p1)  # (8, P)
    tag = prims["tag"]
    me = np.array([np.flatnonzero(tag == i + 1)[0] if legs["ok"][i] else 0 for i in range(4)]).repeat(2)
    hit = (o1 > o0) & (rank[None, :] > rank[me][:, None])
    for k in np.flatnonzero(ok & (s1[:, 0] > s0[:, 0])):
        pieces = [(float(s0[k, 0]), float(s1[k, 0]))]
        for m in np.flatnonzero(hit[k]):
            pieces = subtract_interval(pieces, float(o0[k, m]), float(o1[k, m]))
        if image.occluder != "none":
            for a, b in _occluded(camera, lens, image, p0[k], p1[k]):
                pieces = subtract_interval(pieces, a, b)
        if not pieces:
            continue
        i, j = divmod(int(k), 2)
        fraction[i, j] = sum(b - a for a, b in pieces)
        a0, a1 = max(pieces, key=lambda ab: ab[1] - ab[0])
        d = p1[k] - p0[k]
        segments[i, j] = (p0[k] + a0 * d, p0[k] + a1 * d)
    return segments, fraction


def _occluded(camera: CameraParams, lens: bool, image: ImageOptions, p0: np.ndarray,
              p1: np.ndarray) -> list[tuple[float, float]]:  # fmt: skip
    """Parameter intervals of the segment p0 + s (p1 - p0) [undistorted px] behind the occluder
    (its image through the lens more than half covered), sampled every 0.5 px or less."""
    n = int(min(max(2.0 * np.hypot(*(p1 - p0)), 8.0), 8000.0))
    s = np.linspace(0.0, 1.0, n + 1)
    uv = p0 + s[:, None] * (p1 - p0)
    if lens:
        uv = distort_pixels(camera, uv)
    d = occluder_distance(image, uv)
    inside = d < 0.0
    out = []
    k = 0
    while k <= n:
        if not inside[k]:
            k += 1
            continue
        j = k
        while j < n and inside[j + 1]:
            j += 1
        a = s[k] if k == 0 else s[k] - d[k] / (d[k] - d[k - 1]) * (s[k] - s[k - 1])
        b = s[j] if j == n else s[j] + d[j] / (d[j] - d[j + 1]) * (s[j + 1] - s[j])
        out.append((float(a), float(b)))
        k = j + 1
    return out


def _image_intervals(camera: CameraParams, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter intervals [s0, s1] of segments p0 + s (p1 - p0) (S, 2) [undistorted px] whose image
    (through the lens) is inside the image: -> s0, s1 (S, 1). Sampled every 0.5 px or less, the
    ends refined by linear interpolation of the distance to the image border."""
    W, H = int(camera.width), int(camera.height)
    s0, s1 = np.zeros((len(p0), 1)), np.full((len(p0), 1), -1.0)
    for k in range(len(p0)):
        n = int(min(max(2.0 * np.hypot(*(p1[k] - p0[k])), 8.0), 8000.0))
        s = np.linspace(0.0, 1.0, n + 1)
        uv = distort_pixels(camera, p0[k] + s[:, None] * (p1[k] - p0[k]))
        m = np.minimum(np.minimum(uv[:, 0], W - 1.0 - uv[:, 0]), np.minimum(uv[:, 1], H - 1.0 - uv[:, 1]))
        inside = np.flatnonzero(m >= 0.0)
        if len(inside) == 0:
            continue
        i, j = inside[0], inside[-1]
        s0[k] = s[i] if i == 0 else s[i] - m[i] / (m[i] - m[i - 1]) * (s[i] - s[i - 1])
        s1[k] = s[j] if j == n else s[j] + m[j] / (m[j] - m[j + 1]) * (s[j + 1] - s[j])
    return s0, s1


def clip_segments(polys: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter intervals [s0, s1] of segments p0 + s (p1 - p0), s in [0, 1], inside convex polygons.

    polys (F, K, 3) (interior negative), p0, p1 (S, 2) -> s0, s1 (S, F) (empty when s1 <= s0).
    """
    f0 = np.einsum("fkc,sc->sfk", polys[..., :2], p0) + polys[None, ..., 2]
    f1 = np.einsum("fkc,sc->sfk", polys[..., :2], p1) + polys[None, ..., 2]
    df = f1 - f0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -f0 / df
    lo = np.where(df < 0.0, s, -np.inf).max(axis=2)
    hi = np.where(df > 0.0, s, np.inf).min(axis=2)
    outside = ((df == 0.0) & (f0 >= 0.0)).any(axis=2)
    lo = np.maximum(lo, 0.0)
    hi = np.where(outside, -1.0, np.minimum(hi, 1.0))
    return lo, hi


def subtract_interval(pieces: list[tuple[float, float]], a: float, b: float) -> list[tuple[float, float]]:
    """Intervals minus (a, b)."""
    out = []
    for p, q in pieces:
        if b <= p or a >= q:
            out.append((p, q))
            continue
        if a > p:
            out.append((p, a))
        if b < q:
            out.append((b, q))
    return out
