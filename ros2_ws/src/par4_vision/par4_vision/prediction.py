"""Where the model expects the legs in the image: the tracker's prediction (pure numpy, no rclpy).

A :class:`Prediction` holds, for the four observed legs i1, the model's pixel edge normals
p_n^j (oriented and labelled as in model.md: interior on the negative side, edge 1 with
n . n_hat > 0) and the pixels of the axis ends a = proj(A_i1), b = proj(B_i1), which give the
extent of each edge and the direction A -> B used by the label rule.

:class:`PosePredictor` turns joint positions into a prediction: the pose comes from the forward
geometric model warm-started at the previous pose (vision side only; the controller never uses the
FGM), falling back to the start pose, and the edges from :func:`par4_description.lines.model_edges`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import FGMNotConvergedError, fgm
from par4_description.lines import model_edges
from par4_description.params import Par4Params

__all__ = ["Prediction", "predict_from_pose", "predict_from_joints", "PosePredictor", "StampedBuffer"]


@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted image of the observed legs.

    n_pixel: (4, 2, 3) unit pixel edge normals [leg, edge]; ends: (4, 2, 2) pixels of (A_i1, B_i1);
    in_front: (4,) both axis ends in front of the camera; X: (4,) pose used (x, y, z [m], theta [rad])
    or None; q: (4,) joints used [rad] or None.
    """

    n_pixel: np.ndarray
    ends: np.ndarray
    in_front: np.ndarray
    X: np.ndarray | None = None
    q: np.ndarray | None = None

    def __post_init__(self) -> None:
        if np.shape(self.n_pixel) != (4, 2, 3) or np.shape(self.ends) != (4, 2, 2) or np.shape(self.in_front) != (4,):
            raise ValueError("Prediction: expected n_pixel (4, 2, 3), ends (4, 2, 2), in_front (4,)")


def predict_from_pose(
    params: Par4Params, X: np.ndarray, q: np.ndarray | None = None, camera: CameraModel | None = None
) -> Prediction:
    """Prediction at pose X (4,) with joints q (None: the IGM of X) (seed eqs. 1-5 via model_edges).

    Raises UnreachablePoseError or ValueError (degenerate edge) like model_edges.
    """
    m = model_edges(params, q, X, camera)
    ends_c = np.stack((m.A_c, m.B_c), axis=1)
    in_front = np.all(ends_c[..., 2] > 0.0, axis=1)
    ends = np.where(np.isfinite(m.end_pixels), m.end_pixels, 0.0)
    return Prediction(n_pixel=m.n_p, ends=ends, in_front=in_front, X=m.X.copy(), q=m.q.copy())


def predict_from_joints(
    params: Par4Params, q: np.ndarray, X_guess: np.ndarray | None = None, camera: CameraModel | None = None
) -> Prediction:
    """Prediction at joints q (4,) [rad]: pose by the FGM from X_guess (default: the start pose).

    Raises FGMNotConvergedError when the FGM fails from both X_guess and the start pose.
    """
    q = np.asarray(q, dtype=float)
    guesses = [params.start_pose] if X_guess is None else [np.asarray(X_guess, dtype=float), params.start_pose]
    error: FGMNotConvergedError | None = None
    for X0 in guesses:
        try:
            X = fgm(params.robot, q, X0)
        except FGMNotConvergedError as exc:
            error = exc
            continue
        return predict_from_pose(params, X, q, camera)
    assert error is not None
    raise error


class PosePredictor:
    """Joint positions -> :class:`Prediction`, the FGM warm-started at the previous pose."""

    def __init__(self, params: Par4Params, camera: CameraModel | None = None) -> None:
        self.params = params
        self.camera = camera if camera is not None else CameraModel(params.camera)
        self.last_pose: np.ndarray | None = None

    def predict(self, q: np.ndarray) -> Prediction:
        """Raises FGMNotConvergedError, ValueError (non-finite q, degenerate edge)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions must be 4 finite numbers, got {q.tolist()}")
        p = predict_from_joints(self.params, q, self.last_pose, self.camera)
        self.last_pose = p.X
        return p


class StampedBuffer:
    """A short buffer of (stamp [ns], value); :meth:`at_or_before` gives the closest not after a stamp."""

    def __init__(self, capacity: int = 200) -> None:
        self.capacity = int(capacity)
        self._stamps: list[int] = []
        self._values: list[object] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, value: object) -> None:
        i = bisect.bisect_right(self._stamps, stamp_ns)
        if i > 0 and self._stamps[i - 1] == stamp_ns:  # same stamp: the newer message wins
            self._values[i - 1] = value
            return
        self._stamps.insert(i, stamp_ns)
        self._values.insert(i, value)
        if len(self._stamps) > self.capacity:
            del self._stamps[0], self._values[0]

    def at_or_before(self, stamp_ns: int) -> tuple[int, object] | None:
        i = bisect.bisect_right(self._stamps, stamp_ns)
        if i == 0:
            return None
        return self._stamps[i - 1], self._values[i - 1]
