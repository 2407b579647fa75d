"""Batched robust line fits in the image: total least squares with Tukey IRLS (no Python loop over samples).

A fit takes E edges at once, each with up to M samples: points ``(E, M, 2)`` [px] and a mask
``(E, M)`` of the samples to use. For each edge the weighted total-least-squares line through the
samples is the one through their weighted mean ``mu`` whose normal ``m`` is the minor axis of the
weighted scatter matrix S = sum w (p - mu)(p - mu)^T (closed form of the 2x2 eigenproblem:
the major axis angle is ``0.5 atan2(2 S_xy, S_xx - S_yy)``). The line is returned as the unit
pixel line ``(m_x, m_y, -m . mu)``, i.e. p_n . (u, v, 1) = 0 (model.md "Pixel line").

Robust weights: Tukey's biweight w(r) = (1 - (r / (c s))^2)^2 for |r| < c s, else 0, with
c = 4.685 and the scale s = max(1.4826 MAD(r), s_min) (the floor keeps noise-free samples from
being rejected for sub-pixel quantisation) -- the M-estimator of ViSP's vpMeLine/vpRobust.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LineFit", "fit_lines", "consensus_lines"]

TUKEY_C = 4.685
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True, eq=False)
class LineFit:
    """Result of :func:`fit_lines` for E edges.

    lines: (E, 3) unit-normal pixel lines (m_x, m_y, c) with |(m_x, m_y)| = 1 (NaN-free; zeros where
    fewer than 2 samples); inliers: (E, M) bool, samples with a non-zero final weight;
    residual: (E,) RMS distance of the inliers to the line [px]; count: (E,) number of inliers;
    scale: (E,) robust scale s of the last iteration [px].
    """

    lines: np.ndarray
    inliers: np.ndarray
    residual: np.ndarray
    count: np.ndarray
    scale: np.ndarray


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


# Pairs of ranks (as fractions of the kept samples, in order along the edge) defining the candidate
# lines of :func:`consensus_lines`: every pair at least 0.3 apart among 7 evenly spread ranks.
_Q = np.array([0.04, 0.18, 0.33, 0.5, 0.67, 0.82, 0.96])
_PAIRS = np.array([(i, j) for i in range(7) for j in range(i + 1, 7) if _Q[j] - _Q[i] >= 0.3])


def consensus_lines(points: np.ndarray, mask: np.ndarray, tol: float = 0.5) -> np.ndarray:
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


def fit_lines(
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
        init = consensus_lines(points, mask, consensus_tol) if initial is None else np.asarray(initial, dtype=float)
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
                cl = consensus_lines(points[b], mask[b], consensus_tol)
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
