"""The tracker's output and the line helpers it shares with the node, the CLI and the benchmark.

Conventions (model.md "Edges of a leg", "Pixel line"): an edge is a unit 3-vector line normal,
p_n in pixels (p_n . (u, v, 1) = 0) and c_n in normalised camera coordinates,
c_n = K^T p_n / |K^T p_n|; both are oriented so that the leg's interior lies on the negative side,
and edge 1 of a leg is the one with c_n . n_hat > 0, n_hat parallel to a x b where a, b are the
normalised projections of the axis ends A_i1, B_i1. Arrays are leg-major ``(4, 2, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = [
    "EdgeStatus",
    "EdgeSet",
    "camera_lines",
    "foot",
    "line_through",
    "segment_line_error",
    "label_sign",
]


class EdgeStatus(IntEnum):
    """Why an edge is (in)valid, one value per edge; ``text`` gives a sentence."""

    OK = 0
    NO_PREDICTION = 1  # not tracked and no prediction to initialise from
    OUT_OF_IMAGE = 2  # the predicted leg is (mostly) outside the image or behind the camera
    NOT_FOUND = 3  # the initial search found no leg near the prediction
    TOO_FEW_SAMPLES = 4  # too few samples with the right contrast and polarity survived the fit
    RESIDUAL_TOO_LARGE = 5  # the kept samples are too far from the fitted line
    INCONSISTENT = 6  # the two edges do not enclose a leg of the expected width and direction
    BAD_IMAGE = 7  # wrong size/type, no camera matrix, or no contrast at all (e.g. all black)
    OTHER_EDGE_LOST = 8  # this edge was fine but the other edge of the leg was not
    DEGENERATE = 9  # the leg is seen nearly end-on: too short for its width in the image
    JOINTS_DISAGREE = 10  # the pair of edges does not fit the leg the joints predict (arm end, closure)

    @property
    def text(self) -> str:
        return _STATUS_TEXT[self]


_STATUS_TEXT = {
    EdgeStatus.OK: "tracked",
    EdgeStatus.NO_PREDICTION: "not tracked and no prediction to initialise from",
    EdgeStatus.OUT_OF_IMAGE: "leg predicted outside the image",
    EdgeStatus.NOT_FOUND: "no leg found near the prediction",
    EdgeStatus.TOO_FEW_SAMPLES: "too few good samples",
    EdgeStatus.RESIDUAL_TOO_LARGE: "fit residual too large",
    EdgeStatus.INCONSISTENT: "edges do not enclose a leg of the expected width/direction",
    EdgeStatus.BAD_IMAGE: "unusable image",
    EdgeStatus.OTHER_EDGE_LOST: "other edge of the leg lost",
    EdgeStatus.DEGENERATE: "leg seen nearly end-on (too short for its width)",
    EdgeStatus.JOINTS_DISAGREE: "edges disagree with the joints (off the arm end, or the leg direction)",
}


@dataclass(eq=False)
class EdgeSet:
    """The 8 edges found in one image, leg-major (4, 2, ...).

    normal_pixel, normal_camera: (4, 2, 3) oriented, labelled unit normals (zeros where invalid);
    residual: (4, 2) RMS distance of the kept samples to the line [px]; num_samples: (4, 2) kept;
    valid: (4, 2) bool; status: (4, 2) EdgeStatus values; segments: (4, 2, 2, 2) end points of the
    sampled extent of each edge [px] (zeros where never tracked); initialised: (4,) bool, the leg was
    (re)initialised from the prediction in this frame; samples: (4, 2, M, 2) sample points [px] and
    sample_state (4, 2, M) (0 kept, 1 outside the image, 2 no edge of the right polarity,
    3 contrast too low, 4 rejected by the M-estimator, 5 not used), for drawing and diagnosis.
    """

    normal_pixel: np.ndarray
    normal_camera: np.ndarray
    residual: np.ndarray
    num_samples: np.ndarray
    valid: np.ndarray
    status: np.ndarray
    segments: np.ndarray
    initialised: np.ndarray
    samples: np.ndarray | None = None
    sample_state: np.ndarray | None = None

    @classmethod
    def invalid(cls, status: EdgeStatus, segments: np.ndarray | None = None) -> EdgeSet:
        """All 8 edges invalid with the same status."""
        return cls(
            normal_pixel=np.zeros((4, 2, 3)),
            normal_camera=np.zeros((4, 2, 3)),
            residual=np.zeros((4, 2)),
            num_samples=np.zeros((4, 2), dtype=np.int64),
            valid=np.zeros((4, 2), dtype=bool),
            status=np.full((4, 2), int(status), dtype=np.int64),
            segments=np.zeros((4, 2, 2, 2)) if segments is None else segments,
            initialised=np.zeros(4, dtype=bool),
        )

    def is_finite(self) -> bool:
        """True when every published number (normals, residuals) is finite."""
        return bool(
            np.isfinite(self.normal_pixel).all()
            and np.isfinite(self.normal_camera).all()
            and np.isfinite(self.residual).all()
        )

    def sanitised(self) -> EdgeSet:
        """A copy safe to publish: invalid edges zeroed, every number finite (else the edge is invalid)."""
        finite = (
            np.all(np.isfinite(self.normal_pixel), axis=-1)
            & np.all(np.isfinite(self.normal_camera), axis=-1)
            & np.isfinite(self.residual)
        )
        valid = self.valid & finite
        status = np.where(self.valid & ~finite, int(EdgeStatus.BAD_IMAGE), self.status)
        z3 = ~valid[..., None]
        return EdgeSet(
            normal_pixel=np.where(z3, 0.0, np.nan_to_num(self.normal_pixel)),
            normal_camera=np.where(z3, 0.0, np.nan_to_num(self.normal_camera)),
            residual=np.where(np.isfinite(self.residual), self.residual, 0.0),
            num_samples=np.asarray(self.num_samples, dtype=np.int64),
            valid=valid,
            status=status,
            segments=np.nan_to_num(self.segments),
            initialised=self.initialised.copy(),
            samples=self.samples,
            sample_state=self.sample_state,
        )

    def to_dict(self) -> dict:
        """JSON-ready list of the 8 edges (leg-major), the LegEdge message's fields plus status text."""
        out = []
        for i in range(4):
            for j in range(2):
                st = EdgeStatus(int(self.status[i, j]))
                out.append(
                    {
                        "leg": i + 1,
                        "edge": j + 1,
                        "normal_pixel": [float(v) for v in self.normal_pixel[i, j]],
                        "normal_camera": [float(v) for v in self.normal_camera[i, j]],
                        "residual": float(self.residual[i, j]),
                        "num_samples": int(self.num_samples[i, j]),
                        "valid": bool(self.valid[i, j]),
                        "status": st.name.lower(),
                        "segment": [[float(v) for v in p] for p in self.segments[i, j]],
                    }
                )
        return {"edges": out}


def camera_lines(p_n: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel lines (..., 3) -> unit camera-frame lines c_n = K^T p_n / |K^T p_n| (seed eq. 2).

    Zero rows stay zero (no NaN).
    """
    c = p_n @ K  # row-wise K^T p
    norm = np.linalg.norm(c, axis=-1, keepdims=True)
    return np.where(norm > 0.0, c / np.where(norm > 0.0, norm, 1.0), 0.0)


def foot(line: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Orthogonal projection of pixels (..., 2) onto lines (..., 3) (broadcast) -> (..., 2)."""
    n = line[..., :2]
    nn = (n * n).sum(axis=-1, keepdims=True)
    d = (n * points).sum(axis=-1, keepdims=True) + line[..., 2:3]
    return points - d * n / np.where(nn > 0.0, nn, 1.0)


def line_through(p0: np.ndarray, p1: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Unit-normal lines (..., 3) through pixels p0, p1 (..., 2), normal on the side of reference[..., :2]."""
    d = p1 - p0
    out = np.empty(d.shape[:-1] + (3,))
    nx, ny = out[..., 0], out[..., 1]
    np.negative(d[..., 1], out=nx)
    ny[...] = d[..., 0]
    norm = np.sqrt(nx * nx + ny * ny)
    # one factor per line: 1/|n|, negated where the normal points away from the reference
    f = np.where(nx * reference[..., 0] + ny * reference[..., 1] < 0.0, -1.0, 1.0)
    f /= np.where(norm > 0.0, norm, 1.0)
    nx *= f
    ny *= f
    out[..., 2] = -(nx * p0[..., 0] + ny * p0[..., 1])
    return out


def segment_line_error(line: np.ndarray, segment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of a true segment from a fitted line, RMS and max over the segment [px].

    line (..., 3) pixel line (any scale), segment (..., 2, 2) end points. The distance is linear
    along the segment, d(t) = (1 - t) d0 + t d1, so RMS = sqrt((d0^2 + d0 d1 + d1^2) / 3).
    """
    n = np.linalg.norm(line[..., :2], axis=-1)
    d = ((line[..., None, :2] * segment).sum(axis=-1) + line[..., None, 2]) / n[..., None]
    d0, d1 = d[..., 0], d[..., 1]
    return np.sqrt((d0 * d0 + d0 * d1 + d1 * d1) / 3.0), np.maximum(np.abs(d0), np.abs(d1))


def label_sign(c_n: np.ndarray, a_px: np.ndarray, b_px: np.ndarray, K_inv: np.ndarray) -> np.ndarray:
    """c_n . (a x b) for camera lines (..., 3) and axis-end pixels (..., 2): > 0 for edge 1 (model.md)."""
    ones = np.ones(a_px.shape[:-1] + (1,))
    a = np.concatenate((a_px, ones), axis=-1) @ K_inv.T
    b = np.concatenate((b_px, ones), axis=-1) @ K_inv.T
    return (c_n * np.cross(a, b)).sum(axis=-1)
