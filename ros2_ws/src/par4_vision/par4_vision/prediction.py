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

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import FGMNotConvergedError, fgm, igm
from par4_description.lines import model_edges
from par4_description.params import Par4Params

from .occluders import part_segments
from .predict_kernels import edges_at_pose, fgm_newton

__all__ = ["Prediction", "predict_from_pose", "predict_from_joints", "PosePredictor"]


@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted image of the observed legs.

    n_pixel: (4, 2, 3) unit pixel edge normals [leg, edge]; ends: (4, 2, 2) pixels of (A_i1, B_i1);
    in_front: (4,) both axis ends in front of the camera; X: (4,) pose used (x, y, z [m], theta [rad])
    or None; q: (4,) joints used [rad] or None; axis_ends: (4, 2, 3) (A_i1, B_i1) in F_c [m] and
    radius: the leg radius R [m], for the tracker's check of the edges against the joints
    (:mod:`par4_vision.consistency`; None: not checked); parts_of: computes the robot's other
    parts at this prediction's joints and pose (:attr:`parts`; None: not known); twin_ends: (4, 2, 3)
    (A_i2, B_i2) in F_c [m], the other bar of each parallelogram, for the initialisation to tell the
    observed bar from it (:mod:`par4_vision.init_search`; None: not used).
    """

    n_pixel: np.ndarray
    ends: np.ndarray
    in_front: np.ndarray
    X: np.ndarray | None = None
    q: np.ndarray | None = None
    axis_ends: np.ndarray | None = None
    radius: float = 0.0
    parts_of: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
    twin_ends: np.ndarray | None = None

    def __post_init__(self) -> None:
        if np.shape(self.n_pixel) != (4, 2, 3) or np.shape(self.ends) != (4, 2, 2) or np.shape(self.in_front) != (4,):
            raise ValueError("Prediction: expected n_pixel (4, 2, 3), ends (4, 2, 2), in_front (4,)")

    @cached_property
    def parts(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The ends of the robot's other parts in F_c (N, 2, 3) [m] and their radii (N,) [m] (NaN: not
        in the model), for the sites' weights near them (:func:`par4_vision.occluders.part_segments`),
        computed when first asked (a few hundred microseconds: only a tracker that weights its sites
        asks); None when not known."""
        return None if self.parts_of is None else self.parts_of()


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
    cam = camera if camera is not None else CameraModel(params.camera)
    q, X = m.q.copy(), m.X.copy()
    twin = ends_c + (_bar_offsets(params) @ np.asarray(cam.cRb, dtype=float).T)[:, None]
    return Prediction(n_pixel=m.n_p, ends=ends, in_front=in_front, X=X, q=q, axis_ends=ends_c,
                      radius=float(params.robot.leg_radius),
                      parts_of=lambda: part_segments(params.robot, q, X, cam.cRb, cam.ctb), twin_ends=twin)


def _bar_offsets(params: Par4Params) -> np.ndarray:
    """A_i2 - A_i1 = B_i2 - B_i1 = H_i z_pi in F_b (model.md): -> (4, 3) [m]."""
    r = params.robot
    return np.asarray(r.parallelogram_widths, dtype=float)[:, None] * np.asarray(r.z_p, dtype=float)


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
    """Joint positions -> :class:`Prediction`, the FGM warm-started at the previous pose.

    The model's edges are computed here with the camera-frame constants folded in once (the same
    quantities as :func:`predict_from_pose`, seed eqs. 1-5, to rounding), and the FGM's Newton steps
    and the edges are compiled (:mod:`par4_vision.predict_kernels`); a call with the same q as the
    previous one, from the pose it gave, returns the previous prediction.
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
        self._radius = float(r.leg_radius)
        self._twin = (_bar_offsets(params) @ cRb.T)[:, None]  # A_i2 - A_i1 in F_c
        self._KT = np.asarray(cam.K, dtype=float).T.copy()
        self._K_inv = np.asarray(cam.K_inv, dtype=float)
        self._size = (float(cam.width), float(cam.height))
        self._eh = np.ascontiguousarray(r.eps_h, dtype=float)
        fore = np.asarray(r.forearm_lengths, dtype=float)
        # fgm's constants, as par4_description.geometry.fgm computes them
        self._fgm_k = (fore * fore, 0.5 * (1.0 / fore), 1.0 / fore)
        self._b_minus_P = np.asarray(r.b - r.P, dtype=float)
        reach = float(np.max(np.linalg.norm(r.P, axis=1) + r.arm_lengths + r.forearm_lengths))
        self._reach2 = (10.0 * reach) ** 2
        X0 = np.asarray(params.start_pose, dtype=float)
        q0 = igm(r, X0)
        self._from_pose(q0, self._root(q0, X0))  # loads (or compiles) the kernels now, not at the first image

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
                X = fgm(self.params.robot, q, self._root(q, X0))
            except FGMNotConvergedError as exc:
                error = exc
                continue
            p = self._from_pose(q, X)
            self.last_pose = p.X
            self._last = (q.copy(), p)
            return p
        assert error is not None
        raise error

    def _root(self, q: np.ndarray, X0: np.ndarray) -> np.ndarray:
        """The FGM's root from X0 by the compiled Newton steps (:func:`fgm_newton`), or X0 itself when
        they do not end plainly: ``fgm`` started there then accepts the root at once (and checks it),
        or iterates from X0 as it always did."""
        r = self.params.robot
        cq, sq = np.cos(q), np.sin(q)
        arm = r.arm_lengths
        base = self._b_minus_P - (arm * cq)[:, None] * r.radial  # b_i - A_i (seed eq. 5), as fgm's
        base[:, 2] += arm * sq
        try:
            X, ok = fgm_newton(base, self._eh, *self._fgm_k, np.asarray(X0, dtype=float), 1e-12, 50, self._reach2)
        except np.linalg.LinAlgError:
            return X0
        return X if ok else X0

    def _from_pose(self, q: np.ndarray, X: np.ndarray) -> Prediction:
        """:func:`predict_from_pose` at (q, X) with the constants of __init__ (compiled:
        :func:`edges_at_pose`; falls back to predict_from_pose to raise)."""
        p, px, front, ends, ok = edges_at_pose(q, X, self._A0, self._rad, self._ez, self._cRb, self._B0, self._eh,
                                               self._radius, self._K_inv, self._KT)
        if not ok:
            return predict_from_pose(self.params, X, q, self.camera)  # raises the degenerate-edge error
        q = q.copy()
        robot, cRb, ctb = self.params.robot, self._cRb, self.camera.ctb
        return Prediction(n_pixel=p, ends=px, in_front=front, X=X, q=q, axis_ends=ends, radius=self._radius,
                          parts_of=lambda: part_segments(robot, q, X, cRb, ctb), twin_ends=ends + self._twin)
