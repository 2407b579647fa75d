"""The calibration's least-squares problem: residuals [px] of the edge points to their predicted lines,
their complex-step Jacobian, and identifiability (the gauge-free SVD, unobservable combinations held)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry import FGMNotConvergedError, fgm
from ..params import Par4Params
from .gauge import gauge_matrix
from .model import _dot, _edges, _fgm_batch, _geometry, _undistort
from .observations import Observations
from .parameters import IDX, K1, NAMES, NP, SCALE, CalibrationError, vector_from_params

RANK_TOL = 1e-7  # relative singular value below which a combination counts as unobservable
H_STEP = 1e-30  # complex step


class Problem:
    """The least-squares problem of one set of observations and a model (see the module docstring).

    model: the starting parameters (their gauge is the calibration's); free: names of the
    parameters to estimate (default: all but k1, or all with ``estimate_k1``); the rest are held.
    """

    def __init__(self, obs: Observations, model: Par4Params, estimate_k1: bool = False,
                 fixed: tuple[str, ...] = ()) -> None:
        obs.validate()
        for n in fixed:
            if n not in IDX:
                raise CalibrationError(f"unknown parameter {n!r} to fix (known: {', '.join(NAMES)})")
        self.obs = obs
        self.model = model
        self.v0 = vector_from_params(model)
        cam = model.camera
        self.fx, self.fy, self.cx, self.cy = cam.fx, cam.fy, cam.cx, cam.cy
        self.D = np.array(cam.D, dtype=float)
        self.radius = float(model.robot.leg_radius)
        self.xy_d = np.stack(((obs.points[:, 0] - self.cx) / self.fx, (obs.points[:, 1] - self.cy) / self.fy), axis=1)
        self.fixed_by_user = [n for n in fixed]
        self.free = [k for k in range(NP) if (estimate_k1 or k != K1) and NAMES[k] not in fixed]
        self.C = gauge_matrix(self.v0)
        self._X = np.repeat(self._initial_poses(self.v0)[None], 1, axis=0)  # (1, M, 4) warm start
        self.evaluations = 0

    def _initial_poses(self, v: np.ndarray) -> np.ndarray:
        """Poses of the configurations by the model's checked FGM (branch and mode checked)."""
        model = self.model
        out = np.empty((self.obs.num_configs, 4))
        X = model.start_pose
        for k, qr in enumerate(self.obs.q_read):
            q = model.joints_from_encoders(qr)
            try:
                X = fgm(model.robot, q, X)
            except FGMNotConvergedError:
                try:
                    X = fgm(model.robot, q, model.start_pose)
                except FGMNotConvergedError as exc:
                    raise CalibrationError(f"configuration {k + 1}: the model's FGM fails ({exc})") from None
            out[k] = X
        return out

    # -- the residual and its derivatives --
    def normals(self, v: np.ndarray, X0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Edge normals (B, M, 4, 2, 3) and poses (B, M, 4) for parameter vectors v (B, NP)."""
        g = _geometry(v, self.obs.q_read)
        X0 = np.broadcast_to(self._X if X0 is None else X0, v.shape[:1] + self._X.shape[1:])
        X, res = _fgm_batch(g, X0)
        if not res < 1e-10:
            raise CalibrationError(f"the closures do not converge (max |f| = {res:.3g} m^2): parameters far off")
        return _edges(v, g, X, self.radius), X

    def points_undistorted(self, k1: complex | float) -> np.ndarray:
        """Homogeneous undistorted normalised points (N, 3) with this k1."""
        D = np.array([k1, *self.D[1:]], dtype=np.result_type(k1, float))
        xy = self.xy_d.astype(D.dtype) if not np.any(D) else _undistort(self.xy_d, D)
        return np.concatenate((xy, np.ones((len(xy), 1), dtype=xy.dtype)), axis=1)

    def _distance(self, n: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Signed distance [px] of the points x (N, 3) to their lines; n (B, M, 4, 2, 3) -> (B, N)."""
        o = self.obs
        ln = n[:, o.config, o.leg, o.edge]  # (B, N, 3)
        scale = np.sqrt((ln[..., 0] / self.fx) ** 2 + (ln[..., 1] / self.fy) ** 2)
        return _dot(ln, x) / scale

    def residual(self, v: np.ndarray, update: bool = True) -> np.ndarray:
        """(N,) residuals [px] at the full vector v."""
        n, X = self.normals(v[None])
        if update:
            self._X = X.real
        self.evaluations += 1
        return self._distance(n, self.points_undistorted(v[K1]))[0]

    def jacobian(self, v: np.ndarray, columns: list[int] | None = None) -> np.ndarray:
        """(N, len(columns)) d residual / d v[columns] by the complex step (exact to rounding)."""
        cols = list(range(NP)) if columns is None else list(columns)
        line_cols = [k for k in cols if k != K1]
        J = np.zeros((len(self.obs.points), len(cols)))
        x = self.points_undistorted(v[K1])
        if line_cols:
            V = np.repeat(v[None].astype(complex), len(line_cols), axis=0)
            V[np.arange(len(line_cols)), line_cols] += 1j * H_STEP
            n, _ = self.normals(V)
            d = self._distance(n, x)  # (B, N)
            for b, k in enumerate(line_cols):
                J[:, cols.index(k)] = d[b].imag / H_STEP
        if K1 in cols:
            n, _ = self.normals(v[None])
            xc = self.points_undistorted(complex(v[K1], H_STEP))
            J[:, cols.index(K1)] = self._distance(n.astype(complex), xc)[0].imag / H_STEP
        return J

    # -- identifiability --
    def reduced_basis(self, free: list[int]) -> np.ndarray:
        """(len(free), r) orthonormal basis (in scaled units) of the free parameters' moves that keep
        the gauge: p[free] = p0[free] + SCALE[free] * (N @ eta)."""
        C = self.C[:, free] * SCALE[free]
        rows = C[np.abs(C).sum(axis=1) > 0]
        if len(rows) == 0:
            return np.eye(len(free))
        _, s, vt = np.linalg.svd(rows)
        rank = int((s > 1e-12 * s.max()).sum())
        return vt[rank:].T

    def identify(self, v: np.ndarray, log: Callable[[str], None] | None = None) -> Identifiability:
        """Which free parameters the data see at v: the gauge-free SVD, pivoting out unobservable ones."""
        free = list(self.free)
        J_all = self.jacobian(v, free)
        unobservable: list[dict] = []
        for _ in range(3):  # fix the null space's pivots, then check again (once is enough in practice)
            Nb = self.reduced_basis(free)
            cols = [self.free.index(k) for k in free]
            Jr = (J_all[:, cols] * SCALE[free]) @ Nb
            _, s, Vt = np.linalg.svd(Jr, full_matrices=False)
            small = s < RANK_TOL * s[0]
            if not small.any():
                break
            Z = Nb @ Vt[small].T  # (len(free), d): the unobservable combinations, scaled parameter units
            pivots = _pivots(Z)
            Y = Z @ np.linalg.inv(Z[pivots])  # column c: 1 on pivot c, 0 on the other pivots
            for c, pv in enumerate(pivots):
                vec = Y[:, c]
                order = np.argsort(-np.abs(vec))
                combo = {NAMES[free[j]]: round(float(vec[j]), 3) for j in order[:7] if abs(vec[j]) > 0.02}
                unobservable.append({"fixed": NAMES[free[pv]], "singular_value": float(s[small][c]),
                                     "combination": combo})
                if log:
                    log(f"  not observable: {NAMES[free[pv]]} (moves with {combo}, scaled units); "
                        "held at the model's value")
            for pv in sorted(pivots, reverse=True):
                del free[pv]
        return Identifiability(free=free, basis=Nb, singular_values=s, unobservable=unobservable,
                               condition=float(s[0] / s[-1]))


def _pivots(Z: np.ndarray) -> list[int]:
    """Rows of Z (n, d) to fix, one per column: QR with column pivoting of Z^T (the most null parameters)."""
    from scipy.linalg import qr

    _, _, piv = qr(Z.T, pivoting=True, mode="economic")
    return [int(k) for k in piv[: Z.shape[1]]]


@dataclass
class Identifiability:
    """free: estimated parameter indices; basis: (len(free), r) gauge-free basis (scaled units);
    singular_values (r,) of the scaled, gauge-free Jacobian [px per mm / mrad / 0.01];
    unobservable: the combinations held (fixed parameter, singular value, combination); condition."""

    free: list[int]
    basis: np.ndarray
    singular_values: np.ndarray
    unobservable: list[dict]
    condition: float
