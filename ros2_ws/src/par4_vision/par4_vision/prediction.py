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

import math
from dataclasses import dataclass

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import FGMNotConvergedError, fgm
from par4_description.lines import model_edges
from par4_description.params import Par4Params

__all__ = ["Prediction", "predict_from_pose", "predict_from_joints", "PosePredictor"]


@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted image of the observed legs.

    n_pixel: (4, 2, 3) unit pixel edge normals [leg, edge]; ends: (4, 2, 2) pixels of (A_i1, B_i1);
    in_front: (4,) both axis ends in front of the camera; X: (4,) pose used (x, y, z [m], theta [rad])
    or None; q: (4,) joints used [rad] or None; axis_ends: (4, 2, 3) (A_i1, B_i1) in F_c [m] and
    radius: the leg radius R [m], for the tracker's check of the edges against the joints
    (:mod:`par4_vision.consistency`; None: not checked).
    """

    n_pixel: np.ndarray
    ends: np.ndarray
    in_front: np.ndarray
    X: np.ndarray | None = None
    q: np.ndarray | None = None
    axis_ends: np.ndarray | None = None
    radius: float = 0.0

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
    return Prediction(n_pixel=m.n_p, ends=ends, in_front=in_front, X=m.X.copy(), q=m.q.copy(), axis_ends=ends_c,
                      radius=float(params.robot.leg_radius))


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


# _SKEW[j, 3 i + k] = eps_ijk: (a @ _SKEW).reshape(..., 3, 3) is [a]x, so cross(a, b) = [a]x b.
_SKEW = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_j, 3 * _i + _k], _SKEW[_k, 3 * _i + _j] = 1.0, -1.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (a few numpy calls, unlike np.cross)."""
    return ((a @ _SKEW).reshape(-1, 3, 3) @ b[:, :, None])[:, :, 0]


class PosePredictor:
    """Joint positions -> :class:`Prediction`, the FGM warm-started at the previous pose.

    The model's edges are computed here with the camera-frame constants folded in once (the same
    quantities as :func:`predict_from_pose`, seed eqs. 1-5, to rounding); a call with the same q as
    the previous one, from the pose it gave, returns the previous prediction.
    """

    def __init__(self, params: Par4Params, camera: CameraModel | None = None) -> None:
        self.params = params
        self.camera = camera if camera is not None else CameraModel(params.camera)
        self.last_pose: np.ndarray | None = None
        self._last: tuple[np.ndarray, Prediction] | None = None
        r, cam = params.robot, self.camera
        half = (0.5 * r.parallelogram_widths)[:, None] * r.z_p  # A_i1 = A_i - half_i, B_i1 = B_i - half_i
        cRb = np.asarray(cam.cRb, dtype=float)
        self._cRb = cRb
        self._A0 = (r.P - half) @ cRb.T + cam.ctb  # A_i1 in F_c at q = 0 without the arm: + l_i (c_q r_i - s_q e_z)
        self._rad = r.arm_lengths[:, None] * (r.radial @ cRb.T)  # l_i
        self._ez = r.arm_lengths[:, None] * cRb[:, 2]
        self._B0 = (r.b - half) @ cRb.T + cam.ctb  # B_i1 in F_c at X = 0: + cRb (x, y, z) + eps_i h cRb y_e
        self._eh = r.eps_h[:, None].copy()
        self._radius = float(r.leg_radius)
        self._KT = np.asarray(cam.K, dtype=float).T.copy()
        self._K_inv = np.asarray(cam.K_inv, dtype=float)
        self._size = (float(cam.width), float(cam.height))

    def predict(self, q: np.ndarray) -> Prediction:
        """Raises FGMNotConvergedError, ValueError (non-finite q, degenerate edge)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions must be 4 finite numbers, got {q.tolist()}")
        last = self._last
        if last is not None and last[1].X is self.last_pose and np.array_equal(last[0], q):
            return last[1]
        guesses = [self.params.start_pose] if self.last_pose is None else [self.last_pose, self.params.start_pose]
        error: FGMNotConvergedError | None = None
        for X0 in guesses:
            try:
                X = fgm(self.params.robot, q, X0)
            except FGMNotConvergedError as exc:
                error = exc
                continue
            p = self._from_pose(q, X)
            self.last_pose = p.X
            self._last = (q.copy(), p)
            return p
        assert error is not None
        raise error

    def _from_pose(self, q: np.ndarray, X: np.ndarray) -> Prediction:
        """:func:`predict_from_pose` at (q, X) with the constants of __init__ (falls back to it to raise)."""
        th = float(X[3])
        cq, sq = np.cos(q)[:, None], np.sin(q)[:, None]
        ends = np.empty((4, 2, 3))
        A, B = ends[:, 0], ends[:, 1]
        np.add(self._A0, cq * self._rad, out=A)
        A -= sq * self._ez
        ye = self._cRb @ np.array((-math.sin(th), math.cos(th), 0.0))  # y_e in F_c
        np.add(self._B0, self._cRb @ X[:3], out=B)
        B += self._eh * ye
        d = B - A
        m = _cross(A, d)  # |d| n_vec: A x u = A x d / |d|
        ones = np.ones(3)
        mm, dd = (m * m) @ ones, (d * d) @ ones
        R = self._radius
        n2 = mm / dd  # n^2 (seed eq. 3)
        if not (n2 > R * R).all():
            return predict_from_pose(self.params, X, q, self.camera)  # raises the degenerate-edge error
        # n^j up to the positive factor n: sqrt(n^2 - R^2) n_hat -+ R (u x n_hat), u x n_hat = d x m / (|d| |m|)
        inv_m = 1.0 / np.sqrt(mm)
        c_nh = (np.sqrt(n2 - R * R) * inv_m)[:, None] * m
        s_w = (R * inv_m / np.sqrt(dd))[:, None] * _cross(d, m)
        n_c = np.empty((4, 2, 3))
        np.subtract(c_nh, s_w, out=n_c[:, 0])
        np.negative(c_nh, out=n_c[:, 1])
        n_c[:, 1] -= s_w
        p = n_c @ self._K_inv  # p_n = K^-T c_n / |K^-T c_n| (seed eq. 2)
        p /= np.sqrt((p * p) @ ones)[..., None]
        h = ends @ self._KT  # (4, 2, 3) homogeneous pixels
        front = ends[..., 2:3] > 0.0
        px = h[..., :2] * (1.0 / np.where(front, h[..., 2:3], 1.0))
        px = np.where(front & np.isfinite(px), px, 0.0)  # 0 behind the camera, as predict_from_pose
        return Prediction(n_pixel=p, ends=px, in_front=front[:, :, 0].all(axis=1), X=X, q=q.copy(), axis_ends=ends,
                          radius=self._radius)
