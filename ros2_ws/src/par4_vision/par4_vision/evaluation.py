"""Scoring the tracker against ground truth (benchmarks and tests; numpy only, no renderer import).

Line error (issue 4): the distance of the true edge from the fitted line over the true edge's
visible segment, RMS and max over that segment (:func:`par4_vision.edges.segment_line_error`).
Assignment: a valid detected edge is *wrong* when, over the true visible segment of its edge,
it is closer to another edge of the 16 legs' silhouettes (the other observed legs, the twin legs
i2, the other edge of the same leg) than to its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import leg_ends
from par4_description.lines import edge_normals
from par4_description.params import Par4Params

from .edges import EdgeSet, segment_line_error

__all__ = ["all_leg_edges", "EdgeScore", "score_edges"]


def all_leg_edges(params: Par4Params, q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pixel edges of all 8 forearm legs: -> (4, 2 legs (i1, i2), 2 edges, 3), unit (a, b) normals."""
    cam = CameraModel(params.camera)
    A, B = leg_ends(params.robot, q, X)
    out = np.empty((4, 2, 2, 3))
    for k in range(2):
        A_c = cam.to_camera(A[:, k])
        u = cam.vector_to_camera(B[:, k] - A[:, k])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        p = cam.pixel_line_from_camera(edge_normals(A_c, u, params.robot.leg_radius))
        out[:, k] = p / np.linalg.norm(p[..., :2], axis=-1, keepdims=True)
    return out


@dataclass
class EdgeScore:
    """Per edge (4, 2): rms, max line error [px] (NaN where not scored), scored (valid and visible),
    wrong (valid but nearer another leg's or the twin's edge), visible (ground truth)."""

    rms: np.ndarray
    max: np.ndarray
    scored: np.ndarray
    wrong: np.ndarray
    visible: np.ndarray


def score_edges(
    edges: EdgeSet, true_pixel: np.ndarray, segments: np.ndarray, visible: np.ndarray, all_edges: np.ndarray
) -> EdgeScore:
    """Score the tracker's edges against the renderer's truth.

    true_pixel (4, 2, 3) true edges; segments (4, 2, 2, 2) their visible pieces [px]; visible (4, 2);
    all_edges (4, 2, 2, 3) from :func:`all_leg_edges` (the 16 candidate silhouettes).
    """
    rms = np.full((4, 2), np.nan)
    mx = np.full((4, 2), np.nan)
    wrong = np.zeros((4, 2), dtype=bool)
    scored = edges.valid & visible & np.all(np.isfinite(segments), axis=(-1, -2))
    cand = all_edges.reshape(16, 3)
    for i in range(4):
        for j in range(2):
            if not scored[i, j]:
                continue
            fit = edges.normal_pixel[i, j]
            rms[i, j], mx[i, j] = segment_line_error(fit, segments[i, j])
            # Where the fitted line and each candidate silhouette cross the normals of the own true
            # edge through the segment's ends; the nearest candidate on average is the one detected.
            seg = segments[i, j]
            n = true_pixel[i, j][:2] / np.linalg.norm(true_pixel[i, j][:2])
            ends_h = np.concatenate((seg, np.ones((2, 1))), axis=1)  # (2, 3)
            with np.errstate(divide="ignore", invalid="ignore"):
                s_fit = -(ends_h @ fit) / (fit[:2] @ n)  # (2,)
                s_c = -(ends_h @ cand.T).T / (cand[:, :2] @ n)[:, None]  # (16, 2)
            s_c = np.where(np.abs(cand[:, :2] @ n)[:, None] > 0.2, s_c, np.inf)  # nearly perpendicular: no rival
            gaps = np.abs(s_c - s_fit[None, :]).mean(axis=1)
            own_k = 4 * i + j  # (leg i, observed leg i1, edge j) in the (4, 2, 2) order
            wrong[i, j] = int(np.argmin(gaps)) != own_k
    return EdgeScore(rms=rms, max=mx, scored=scored, wrong=wrong, visible=visible.copy())
