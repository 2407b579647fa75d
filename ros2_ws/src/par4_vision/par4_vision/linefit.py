"""Batched robust line fits in the image: total least squares with Tukey IRLS (compiled, :mod:`.kernels`).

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

from .kernels import MAD_TO_SIGMA, TUKEY_C, consensus, fit_edges

__all__ = ["LineFit", "fit_lines", "consensus_lines", "TUKEY_C", "MAD_TO_SIGMA"]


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


def consensus_lines(points: np.ndarray, mask: np.ndarray, tol: float = 0.5) -> np.ndarray:
    """A robust first line per edge: the best of a fixed set of candidates, RANSAC-like but deterministic.

    The candidates join kept samples at set ranks along the edge (pairs of ranks 0.04 ... 0.96 of
    the kept samples at least 0.3 apart, 15 of them); the one with the most kept samples within
    ``tol`` px wins (the first on a tie). Used where the origin line is poor (outliers near half
    the samples, e.g. the border of a part seen in front of the leg's end, or a rotated search
    origin). points (E, M, 2) ordered along each edge, mask (E, M) -> lines (E, 3) with unit normals
    (zeros with fewer than 2 samples). Compiled: :func:`par4_vision.kernels.consensus`.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return consensus(pts, np.ascontiguousarray(mask, dtype=np.bool_), float(tol))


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
    instead; without ``initial``, every edge starts from the consensus when this is given (at least
    one IRLS iteration is then run whatever ``iterations``).
    Edges with fewer than 2 samples get a zero line and count 0. The moments are taken about each
    edge's mean sample, so no precision is lost to the size of the image coordinates.
    """
    E, M = np.shape(mask)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    msk = np.ascontiguousarray(mask, dtype=np.bool_)
    dummy = np.zeros((E, 3))
    ref = dummy if reference is None else np.ascontiguousarray(reference, dtype=np.float64)
    ini = dummy if initial is None else np.ascontiguousarray(initial, dtype=np.float64)
    lines, inliers, residual, count, scale = fit_edges(
        pts,
        msk,
        ref,
        reference is not None,
        int(iterations),
        float(scale_floor),
        ini,
        initial is not None,
        consensus_above is not None,
        float(np.inf if consensus_above is None else consensus_above),
        float(consensus_tol),
        np.ones((E, M)),
    )
    return LineFit(lines=lines, inliers=inliers, residual=residual, count=count, scale=scale)
