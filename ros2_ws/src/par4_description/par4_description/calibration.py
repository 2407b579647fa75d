"""Calibration of the robot and the camera from leg edges (the seed's future work; no rclpy).

The data are, per configuration k, the encoder readings q_read_k and the edge points the tracker
found in the image (raw pixels, where the lens put them), each labelled (leg i, edge j). The
model predicts, from a parameter vector p, the pose X_k by the forward geometric model
(seed eq. 6 closures with leg i's own geometry, q = q_read + dq) and the two silhouette lines of
each observed leg i1 (seed eqs. 3-5, model.md "Edges of a leg"). The residual of a point is its
signed distance [px] to its predicted line, in undistorted pixels: the point is undistorted with
the k1 of p (plumb_bob, model.md), the line is c_n . (x, y, 1) = 0 and the distance is
c_n . x / |(c_n,x / fx, c_n,y / fy)|.

Parameter vector (file units are metres and degrees; p holds metres and radians), :data:`NAMES`:
camera position btc (3) and roll, pitch, yaw (3); per leg P_i (3), alpha_i, l_i, L_i, H_i, b_i (3);
the nacelle rod h; the encoder offsets dq_i (4); k1. The intrinsics fx fy cx cy, k2 p1 p2 k3 and
the leg radius R are held at the model's values (an intrinsic calibration gives them).

Gauge (the base frame is not seen by a fixed camera, model.md "Gauge"): F_b is the frame in which
the centroid of the observed legs' motor points P_i1 = P_i - (H_i/2) z_pi and the sum of their
tangential displacements t_i . (P_i1 - P_i1^0) are the model's (nominal model: the centroid is O,
in the motor plane z = 0, and the motor points keep their azimuths on average), and C4 is the point
for which the centroid of the nacelle points b_i1 = b_i - (H_i/2) z_pi is the model's (nominal:
C4 is the centroid of the ball joints). 7 linear constraints: a translation and a rotation about
z_b of F_b, and a translation of C4, change no image and no reading.

Identifiability is computed: the SVD of the Jacobian of the residuals in the gauge-free
coordinates (parameters scaled to 1 mm, 1 mrad, 0.01 for k1); a singular value below
``RANK_TOL`` of the largest is a combination the data cannot see: its largest parameter is held
at the model's value and reported, and the check is repeated. With one observed leg per forearm
the widths H_i are such combinations (a change of H_i moves A_i1 and B_i1 along z_pi, as a change
of P_i and b_i along z_pi does). The Jacobian is a complex-step derivative of the same code
(exact to rounding; the tests check it against central finite differences).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .geometry import FGMNotConvergedError, fgm
from .params import Par4Params, params_from_dict, params_to_dict, rpy_to_matrix

__all__ = [
    "NAMES",
    "CalibrationError",
    "Observations",
    "Problem",
    "Solution",
    "vector_from_params",
    "params_from_vector",
    "to_gauge",
    "gauge_params",
    "effective_errors",
    "ideal_observations",
    "solve",
    "residual_stats",
    "write_calibrated",
]

EPS_LEG = np.array([1.0, 1.0, 0.0, 0.0])
RANK_TOL = 1e-7  # relative singular value below which a combination counts as unobservable
H_STEP = 1e-30  # complex step


def _names() -> list[str]:
    n = ["camera.x", "camera.y", "camera.z", "camera.roll", "camera.pitch", "camera.yaw"]
    for i in range(1, 5):
        n += [f"P{i}.x", f"P{i}.y", f"P{i}.z", f"alpha{i}", f"l{i}", f"L{i}", f"H{i}", f"b{i}.x", f"b{i}.y", f"b{i}.z"]
    n += ["h", "dq1", "dq2", "dq3", "dq4", "k1"]
    return n


NAMES: list[str] = _names()
NP = len(NAMES)  # 52
IDX = {n: k for k, n in enumerate(NAMES)}
ANGLES = {k for k, n in enumerate(NAMES) if n.startswith(("camera.r", "camera.p", "camera.yaw", "alpha", "dq"))}
K1 = IDX["k1"]
# Scale of each parameter in the solver and in the identifiability figures: 1 mm, 1 mrad, 0.01 (k1)
SCALE = np.array([1e-2 if k == K1 else 1e-3 for k in range(NP)])


class CalibrationError(ValueError):
    """The data cannot give a calibration (too few configurations, a leg never seen, ...)."""


def _leg(i: int, k: int) -> int:
    return 6 + 10 * i + k


# ------------------------------------------------------------------------------------------------
# Parameters <-> vector


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`par4_description.params.rpy_to_matrix` (|pitch| < 90 deg): -> (roll, pitch, yaw)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def vector_from_params(p: Par4Params) -> np.ndarray:
    """The full parameter vector (NP,) of a parameter set (metres, radians)."""
    r, c = p.robot, p.camera
    v = np.zeros(NP)
    v[0:3] = c.btc
    v[3:6] = c.rpy
    for i in range(4):
        v[_leg(i, 0):_leg(i, 3)] = r.P[i]
        v[_leg(i, 3)] = r.alpha[i]
        v[_leg(i, 4)] = r.arm_lengths[i]
        v[_leg(i, 5)] = r.forearm_lengths[i]
        v[_leg(i, 6)] = r.parallelogram_widths[i]
        v[_leg(i, 7):_leg(i, 10)] = r.b[i]
    v[IDX["h"]] = r.nacelle_rod
    v[IDX["dq1"]:IDX["dq1"] + 4] = p.joint_offsets
    v[K1] = c.D[0]
    return v


def params_dict_from_vector(model: Par4Params, v: np.ndarray) -> dict:
    """The model's file layout with the calibrated quantities of ``v`` put in (file units)."""
    d = params_to_dict(model)
    legs = []
    for i in range(4):
        legs.append({
            "motor_point": [float(x) for x in v[_leg(i, 0):_leg(i, 3)]],
            "motor_axis_angle_deg": math.degrees(float(v[_leg(i, 3)])),
            "arm_length": float(v[_leg(i, 4)]),
            "forearm_length": float(v[_leg(i, 5)]),
            "parallelogram_width": float(v[_leg(i, 6)]),
            "nacelle_point": [float(x) for x in v[_leg(i, 7):_leg(i, 10)]],
        })
    d["robot"]["legs"] = legs
    d["robot"]["nacelle_rod"] = float(v[IDX["h"]])
    d["joint_offsets_deg"] = [math.degrees(float(a)) for a in v[IDX["dq1"]:IDX["dq1"] + 4]]
    d["camera"]["position"] = [float(x) for x in v[0:3]]
    d["camera"]["rpy_deg"] = [math.degrees(float(a)) for a in v[3:6]]
    d["camera"]["distortion"] = [float(v[K1]), *[float(x) for x in d["camera"]["distortion"][1:]]]
    return d


def params_from_vector(model: Par4Params, v: np.ndarray) -> Par4Params:
    """A validated parameter set: the model with the quantities of ``v``."""
    return params_from_dict(params_dict_from_vector(model, v))


# ------------------------------------------------------------------------------------------------
# Gauge


def _z_p(alpha: np.ndarray) -> np.ndarray:
    return np.stack((-np.sin(alpha), np.cos(alpha), np.zeros_like(alpha)), axis=-1)


def _effective_points(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P_i1, b_i1), each (4, 3): the observed legs' motor and nacelle points, X_i - (H_i/2) z_pi."""
    P = np.array([v[_leg(i, 0):_leg(i, 3)] for i in range(4)])
    b = np.array([v[_leg(i, 7):_leg(i, 10)] for i in range(4)])
    alpha = np.array([v[_leg(i, 3)] for i in range(4)])
    half = 0.5 * np.array([v[_leg(i, 6)] for i in range(4)])[:, None] * _z_p(alpha)
    return P - half, b - half


def gauge_matrix(v0: np.ndarray) -> np.ndarray:
    """(7, NP) linear constraints C of the gauge (module docstring), linearised at v0 in H and alpha
    (H and alpha enter P_i1 = P_i - (H_i/2) z_pi(alpha_i); the constraint is exact in P and b)."""
    C = np.zeros((7, NP))
    alpha0 = np.array([v0[_leg(i, 3)] for i in range(4)])
    t = np.stack((-np.sin(alpha0), np.cos(alpha0), np.zeros(4)), axis=-1)  # tangential directions
    for i in range(4):
        for a in range(3):
            C[a, _leg(i, a)] = 0.25
            C[4 + a, _leg(i, 7 + a)] = 0.25
        C[3, _leg(i, 0):_leg(i, 3)] = t[i]
    return C


def to_gauge(v: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
    """The same robot and camera (no image, no reading changes) in the gauge of ``v_ref``: F_b turned
    about z_b and moved, C4 moved, so that the 7 gauge quantities of ``v`` are those of ``v_ref``."""
    P1, b1 = _effective_points(v)
    P0, b0 = _effective_points(v_ref)
    alpha0 = np.array([v_ref[_leg(i, 3)] for i in range(4)])
    t0 = np.stack((-np.sin(alpha0), np.cos(alpha0), np.zeros(4)), axis=-1)
    c1, c0 = P1.mean(axis=0), P0.mean(axis=0)

    def rz(psi: float) -> np.ndarray:
        return rpy_to_matrix([0.0, 0.0, psi])

    def g(psi: float) -> float:
        Pn = (P1 - c1) @ rz(psi).T + c0
        return float(np.sum(t0 * (Pn - P0)))

    psi = 0.0
    for _ in range(30):  # Newton on the yaw (g is smooth, a few steps)
        d = (g(psi + 1e-7) - g(psi - 1e-7)) / 2e-7
        step = g(psi) / d
        psi -= step
        if abs(step) < 1e-15:
            break
    R = rz(psi)
    t = c0 - R @ c1
    tb = b0.mean(axis=0) - R @ b1.mean(axis=0)
    out = v.copy()
    out[0:3] = R @ v[0:3] + t
    out[3:6] = matrix_to_rpy(R @ rpy_to_matrix(v[3:6]))
    for i in range(4):
        out[_leg(i, 0):_leg(i, 3)] = R @ v[_leg(i, 0):_leg(i, 3)] + t
        out[_leg(i, 3)] = v[_leg(i, 3)] + psi
        out[_leg(i, 7):_leg(i, 10)] = R @ v[_leg(i, 7):_leg(i, 10)] + tb
    return out


def gauge_params(world: Par4Params, model: Par4Params) -> Par4Params:
    """``world`` expressed in the calibration's gauge of ``model`` (:func:`to_gauge`): the same robot.
    Goals and pose errors in the benchmarks are taken in this frame."""
    return params_from_vector(world, to_gauge(vector_from_params(world), vector_from_params(model)))


def effective_errors(v_est: np.ndarray, v_true: np.ndarray, v_ref: np.ndarray) -> dict[str, float]:
    """Errors of an estimate against the truth, both in the gauge of ``v_ref``, in the quantities the
    edges see (P_i1, b_i1 instead of P_i, H_i, b_i): name -> error [mm, deg, or k1 units]."""
    a, b = to_gauge(v_est, v_ref), to_gauge(v_true, v_ref)
    Pa, ba = _effective_points(a)
    Pb, bb = _effective_points(b)
    out: dict[str, float] = {}
    for k, n in enumerate(("camera.x", "camera.y", "camera.z")):
        out[n] = (a[k] - b[k]) * 1e3
    Ra, Rb = rpy_to_matrix(a[3:6]), rpy_to_matrix(b[3:6])
    # rotation angle between the two orientations, 2 asin(|Ra - Rb|_F / sqrt(8)) (exact, and accurate when small)
    out["camera.angle"] = math.degrees(2.0 * math.asin(min(1.0, float(np.linalg.norm(Ra - Rb)) / math.sqrt(8.0))))
    for i in range(4):
        for k, ax in enumerate("xyz"):
            out[f"P{i + 1}1.{ax}"] = (Pa[i, k] - Pb[i, k]) * 1e3
            out[f"b{i + 1}1.{ax}"] = (ba[i, k] - bb[i, k]) * 1e3
        out[f"alpha{i + 1}"] = math.degrees(a[_leg(i, 3)] - b[_leg(i, 3)])
        out[f"l{i + 1}"] = (a[_leg(i, 4)] - b[_leg(i, 4)]) * 1e3
        out[f"L{i + 1}"] = (a[_leg(i, 5)] - b[_leg(i, 5)]) * 1e3
        out[f"dq{i + 1}"] = math.degrees(a[IDX["dq1"] + i] - b[IDX["dq1"] + i])
    out["h"] = (a[IDX["h"]] - b[IDX["h"]]) * 1e3
    out["k1"] = a[K1] - b[K1]
    return out


def error_summary(errors: dict[str, float]) -> dict[str, float]:
    """Worst absolute error per kind: lengths_points_mm, camera_position_mm, camera_angle_deg,
    axis_angle_deg, joint_offset_deg, k1."""
    def worst(pred: Callable[[str], bool]) -> float:
        vals = [abs(v) for k, v in errors.items() if pred(k)]
        return max(vals) if vals else 0.0

    return {
        "lengths_points_mm": worst(lambda k: k[0] in "PblLh" and not k.startswith("camera")),
        "camera_position_mm": worst(lambda k: k in ("camera.x", "camera.y", "camera.z")),
        "camera_angle_deg": worst(lambda k: k == "camera.angle"),
        "axis_angle_deg": worst(lambda k: k.startswith("alpha")),
        "joint_offset_deg": worst(lambda k: k.startswith("dq")),
        "k1": worst(lambda k: k == "k1"),
    }


# ------------------------------------------------------------------------------------------------
# Observations


@dataclass
class Observations:
    """Edge points in M configurations.

    q_read (M, 4): encoder readings [rad]; points (N, 2): raw image points [px] (in the distorted
    image, as the lens put them); config, leg, edge (N,): configuration 0..M-1, leg 0..3, edge 0..1
    of each point; X_true (M, 4) or None: the true poses (simulation only); meta: how they were made.
    """

    q_read: np.ndarray
    points: np.ndarray
    config: np.ndarray
    leg: np.ndarray
    edge: np.ndarray
    X_true: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_configs(self) -> int:
        return int(len(self.q_read))

    def subset(self, configs: np.ndarray | list[int]) -> Observations:
        """The observations of the listed configurations, renumbered 0..len-1."""
        configs = np.asarray(configs, dtype=int)
        remap = np.full(self.num_configs, -1)
        remap[configs] = np.arange(len(configs))
        keep = remap[self.config] >= 0
        return Observations(
            q_read=self.q_read[configs].copy(), points=self.points[keep].copy(), config=remap[self.config[keep]],
            leg=self.leg[keep].copy(), edge=self.edge[keep].copy(),
            X_true=None if self.X_true is None else self.X_true[configs].copy(), meta=dict(self.meta),
        )

    def save(self, path: str | Path) -> Path:
        """Write as a .npz file (arrays, and ``meta`` as JSON); the path is written as given."""
        p = Path(path)
        arrays = {"q_read": self.q_read, "points": self.points, "config": self.config, "leg": self.leg,
                  "edge": self.edge, "meta": np.array(json.dumps(self.meta))}
        if self.X_true is not None:
            arrays["X_true"] = self.X_true
        with open(p, "wb") as f:
            np.savez_compressed(f, format=np.array("par4-calibration-observations-1"), **arrays)
        return p

    @classmethod
    def load(cls, path: str | Path) -> Observations:
        """Read a file of :meth:`save`; CalibrationError naming the file on any problem."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                if "format" not in z.files or str(z["format"]) != "par4-calibration-observations-1":
                    raise CalibrationError(f"{p}: not a par4 calibration observation file")
                obs = cls(q_read=np.asarray(z["q_read"], dtype=float), points=np.asarray(z["points"], dtype=float),
                          config=np.asarray(z["config"], dtype=int), leg=np.asarray(z["leg"], dtype=int),
                          edge=np.asarray(z["edge"], dtype=int),
                          X_true=np.asarray(z["X_true"], dtype=float) if "X_true" in z.files else None,
                          meta=json.loads(str(z["meta"])))
        except CalibrationError:
            raise
        except FileNotFoundError:
            raise CalibrationError(f"{p}: no such file") from None
        except Exception as exc:  # zip, pickle, key or JSON errors: a corrupt file
            why = f"{type(exc).__name__}: {exc}"
            raise CalibrationError(f"{p}: unreadable or corrupt observation file ({why})") from None
        obs.validate(str(p))
        return obs

    def validate(self, where: str = "observations") -> None:
        """Shapes, ranges and finiteness; CalibrationError naming what is wrong."""
        M = self.num_configs
        if M == 0 or len(self.points) == 0:
            raise CalibrationError(f"{where}: empty (no configuration or no edge point)")
        if self.q_read.shape != (M, 4) or self.points.shape[1:] != (2,):
            raise CalibrationError(f"{where}: bad array shapes q_read {self.q_read.shape}, points {self.points.shape}")
        n = len(self.points)
        if not (len(self.config) == len(self.leg) == len(self.edge) == n):
            raise CalibrationError(f"{where}: point labels and points differ in length")
        if not (np.isfinite(self.q_read).all() and np.isfinite(self.points).all()):
            raise CalibrationError(f"{where}: non-finite joint readings or edge points")
        if (self.config.min() < 0 or self.config.max() >= M or self.leg.min() < 0 or self.leg.max() > 3
                or self.edge.min() < 0 or self.edge.max() > 1):
            raise CalibrationError(f"{where}: point labels out of range")


def check_data(obs: Observations, min_configs: int = 8, min_points: int = 3) -> None:
    """Refuse data that cannot calibrate, naming why: fewer than ``min_configs`` configurations, all
    at (nearly) one pose, or a leg seen (with at least ``min_points`` points on both edges) in fewer
    than ``min_configs`` configurations."""
    obs.validate()
    M = obs.num_configs
    if M < min_configs:
        raise CalibrationError(f"too few configurations: {M} (at least {min_configs} needed)")
    spread = np.degrees(obs.q_read.max(axis=0) - obs.q_read.min(axis=0))
    if float(spread.max()) < 0.5:
        raise CalibrationError(
            f"degenerate configurations: all {M} are at one pose (joint spread {spread.max():.3g} deg < 0.5 deg)")
    counts = np.zeros((M, 4, 2), dtype=int)
    np.add.at(counts, (obs.config, obs.leg, obs.edge), 1)
    seen = (counts >= min_points).all(axis=2).sum(axis=0)  # configurations where each leg has both edges
    for i in range(4):
        if seen[i] == 0:
            raise CalibrationError(f"leg {i + 1} is never seen (no configuration with both of its edges)")
        if seen[i] < min_configs:
            raise CalibrationError(
                f"leg {i + 1} is seen in only {int(seen[i])} configurations (at least {min_configs} needed)")


# ------------------------------------------------------------------------------------------------
# The forward model, vectorised over a batch of parameter vectors (complex-safe for the complex step)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack((a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]), axis=-1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=-1)


def _rot(rpy: np.ndarray) -> np.ndarray:
    """(B, 3) -> (B, 3, 3) bRc = Rz Ry Rx (complex-safe)."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:1] + (3, 3), dtype=rpy.dtype)
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def _geometry(v: np.ndarray, q_read: np.ndarray):
    """Arm ends and closure pieces: v (B, NP), q_read (M, 4) -> dict of (B, M, 4, ...) arrays."""
    legs = v[:, 6:46].reshape(-1, 4, 10)
    P, alpha, arm, fore, H, b = legs[..., 0:3], legs[..., 3], legs[..., 4], legs[..., 5], legs[..., 6], legs[..., 7:10]
    h = v[:, IDX["h"]]
    dq = v[:, IDX["dq1"]:IDX["dq1"] + 4]
    q = q_read[None] + dq[:, None, :]  # (B, M, 4)
    ca, sa = np.cos(alpha), np.sin(alpha)
    zero = np.zeros_like(ca)
    radial = np.stack((ca, sa, zero), axis=-1)[:, None]  # (B, 1, 4, 3)
    z_p = np.stack((-sa, ca, zero), axis=-1)[:, None]
    x_p = np.cos(q)[..., None] * radial
    x_p = x_p + np.stack((np.zeros_like(q), np.zeros_like(q), -np.sin(q)), axis=-1)
    A = P[:, None] + arm[:, None, :, None] * x_p  # (B, M, 4, 3)
    return {"A": A, "z_p": z_p, "b": b[:, None], "h": h, "fore": fore, "H": H}


def _ball_joints(g: dict, X: np.ndarray) -> np.ndarray:
    """B_i = C4 + eps_i h y_e + b_i: X (B, M, 4) -> (B, M, 4, 3)."""
    th = X[..., 3]
    y_e = np.stack((-np.sin(th), np.cos(th), np.zeros_like(th)), axis=-1)  # (B, M, 3)
    eh = EPS_LEG[None, None, :, None] * g["h"][:, None, None, None]
    return X[..., None, :3] + eh * y_e[..., None, :] + g["b"]


def _fgm_batch(g: dict, X0: np.ndarray, iterations: int = 30, tol: float = 1e-13) -> tuple[np.ndarray, float]:
    """Newton on the closures |B_i - A_i|^2 = L_i^2 (seed eq. 6) from X0 (B, M, 4) -> (X, max |f| [m^2])."""
    X = X0.astype(g["A"].dtype, copy=True)
    fore2 = (g["fore"] * g["fore"])[:, None, :]
    eh = EPS_LEG[None, None, :] * g["h"][:, None, None]
    res = math.inf
    for _ in range(iterations):
        d = _ball_joints(g, X) - g["A"]
        f = _dot(d, d) - fore2
        res = float(np.max(np.abs(f.real)))
        th = X[..., 3]
        dy = np.stack((-np.cos(th), -np.sin(th), np.zeros_like(th)), axis=-1)  # d y_e / d theta
        J = np.empty(f.shape + (4,), dtype=X.dtype)
        J[..., :3] = 2.0 * d
        J[..., 3] = 2.0 * eh * _dot(d, dy[..., None, :])
        step = np.linalg.solve(J, f[..., None])[..., 0]
        X = X - step
        if res < tol and float(np.max(np.abs(step.real))) < 1e-13:
            break
    return X, res


def _edges(v: np.ndarray, g: dict, X: np.ndarray, radius: float) -> np.ndarray:
    """Camera-frame edge normals of the observed legs i1 (seed eq. 3 as in model.md): -> (B, M, 4, 2, 3)."""
    half = 0.5 * g["H"][:, None, :, None] * g["z_p"]
    A1 = g["A"] - half
    B1 = _ball_joints(g, X) - half
    bRc = _rot(v[:, 3:6])[:, None, None]  # (B, 1, 1, 3, 3)
    btc = v[:, None, None, 0:3]
    # p_c = cRb (p_b - btc) = bRc^T (p_b - btc): as rows, (p_b - btc) @ bRc
    A_c = ((A1 - btc)[..., None, :] @ bRc)[..., 0, :]
    d_c = ((B1 - A1)[..., None, :] @ bRc)[..., 0, :]
    u = d_c / np.sqrt(_dot(d_c, d_c))[..., None]
    n_vec = _cross(A_c, u)
    n = np.sqrt(_dot(n_vec, n_vec))
    n_hat = n_vec / n[..., None]
    w = _cross(u, n_hat)
    s = radius / n
    c = np.sqrt(n * n - radius * radius) / n
    cn, sw = c[..., None] * n_hat, s[..., None] * w
    return np.stack((cn - sw, -cn - sw), axis=-2)


def _undistort(xy_d: np.ndarray, D: np.ndarray, iterations: int = 30) -> np.ndarray:
    """plumb_bob inverse by Newton (complex-safe in D): (N, 2) -> (N, 2) (model: par4_description.distortion)."""
    k1, k2, p1, p2, k3 = D
    xy = xy_d.astype(np.result_type(xy_d, np.asarray(D)), copy=True)
    for _ in range(iterations):
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        fx = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xy_d[:, 0]
        fy = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - xy_d[:, 1]
        j00 = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
        j11 = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
        det = j00 * j11 - j01 * j01
        dx = (j11 * fx - j01 * fy) / det
        dy = (-j01 * fx + j00 * fy) / det
        xy = xy - np.stack((dx, dy), axis=-1)
        if float(np.max(np.abs(dx.real)) + np.max(np.abs(dy.real))) < 1e-15:
            break
    return xy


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


@dataclass
class Solution:
    """The outcome of :func:`solve`."""

    v: np.ndarray  # full vector
    v0: np.ndarray  # the start model
    params: Par4Params
    ident: Identifiability
    std: dict[str, float]  # name -> standard deviation [m, rad, or k1 units] of the estimated ones
    rms_before: float  # [px], every point under the start model
    rms_after: float  # [px], the points used, under the solution
    residual_before: np.ndarray  # (N,) every point
    residual_after: np.ndarray  # (N,) every point (dropped edges included)
    iterations: int
    seconds: float
    cost: float
    status: str
    fixed: list[str]  # held parameters: unobservable ones and those not estimated
    num_points: int  # used
    num_configs: int
    rejected: list = field(default_factory=list)  # [configuration, leg, edge] (1-based) of the edges dropped
    used: np.ndarray | None = None  # (N,) bool: the points used in the final fit

    def report(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "configurations": self.num_configs, "points": self.num_points,
            "rms_before_px": self.rms_before, "rms_after_px": self.rms_after,
            "iterations": self.iterations, "seconds": self.seconds, "status": self.status,
            "rejected_edges_config_leg_edge": self.rejected,
            "estimated": [NAMES[k] for k in self.ident.free],
            "held": self.fixed,
            "unobservable": self.ident.unobservable,
            "singular_values": [float(s) for s in self.ident.singular_values],
            "condition_number": self.ident.condition,
            "std": {k: _file_units(k, v) for k, v in self.std.items()},
        }


def _file_units(name: str, value: float) -> float:
    k = IDX[name]
    if k in ANGLES:
        return math.degrees(value)
    return value if k == K1 else value * 1e3  # mm


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r))) if len(r) else math.nan


def _fit(prob: Problem, v_start: np.ndarray, free: list[int], Nb: np.ndarray, loss: str, f_scale: float,
         max_iterations: int, log: Callable[[str], None] | None, stage: str) -> tuple[np.ndarray, int, Any]:
    """One least_squares run over the gauge-free coordinates xi: v[free] = v_start[free] + S (Nb xi)."""
    from scipy.optimize import least_squares

    Sf = SCALE[free]
    n_res = len(prob.obs.points)

    def full(xi: np.ndarray) -> np.ndarray:
        v = v_start.copy()
        v[free] += Sf * (Nb @ xi)
        return v

    state = {"it": 0}

    def fun(xi: np.ndarray) -> np.ndarray:
        try:
            return prob.residual(full(xi))
        except CalibrationError:
            return np.full(n_res, 1e3)  # a trial step too far: large residual, the trust region shrinks

    def jac(xi: np.ndarray) -> np.ndarray:
        v = full(xi)
        J = prob.jacobian(v, free)
        state["it"] += 1
        if log:
            r = prob.residual(v, update=False)
            log(f"  {stage} iteration {state['it']}: cost {0.5 * float(r @ r):.6g} px^2, RMS {_rms(r):.4f} px")
        return (J * Sf) @ Nb

    res = least_squares(fun, np.zeros(Nb.shape[1]), jac=jac, method="trf", loss=loss, f_scale=f_scale,
                        x_scale=1.0, max_nfev=max_iterations, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return full(res.x), state["it"], res


def edge_rms(obs: Observations, r: np.ndarray) -> dict[tuple[int, int, int], float]:
    """RMS residual [px] of each observed edge: (configuration, leg, edge) -> RMS."""
    key = (obs.config * 4 + obs.leg) * 2 + obs.edge
    ss = np.bincount(key, weights=r * r)
    n = np.bincount(key)
    return {(int(k) // 8, (int(k) // 2) % 4, int(k) % 2): float(math.sqrt(ss[k] / n[k])) for k in np.flatnonzero(n)}


def solve(obs: Observations, model: Par4Params, estimate_k1: bool = False, fixed: tuple[str, ...] = (),
          loss: str = "huber", f_scale: float = 1.0, log: Callable[[str], None] | None = None,
          min_configs: int = 8, max_iterations: int = 100, reject_px: float = 1.0) -> Solution:
    """Estimate the observable parameters by ``scipy.optimize.least_squares`` (trust-region
    reflective) from ``model`` (module docstring), in two stages: (1) Cauchy loss with a 1 px scale
    over all points, which lets an edge the tracker took on the wrong bar (leg i2 beside i1: it
    happens when the model's prediction is a leg width off) sit at its 20-30 px instead of pulling
    the solution; (2) edges whose RMS residual after (1) exceeds ``reject_px`` are dropped (reported)
    and the rest are fitted again with ``loss`` (default Huber) and ``f_scale`` [px].

    Raises CalibrationError (data unusable: :func:`check_data`, or a model that cannot close)."""
    t0 = time.perf_counter()
    check_data(obs, min_configs=min_configs)
    prob = Problem(obs, model, estimate_k1=estimate_k1, fixed=fixed)
    v0 = prob.v0.copy()
    r0 = prob.residual(v0)
    if log:
        log(f"{obs.num_configs} configurations, {len(r0)} edge points; residual before: {_rms(r0):.3f} px RMS")
    ident = prob.identify(v0, log)
    if log:
        log(f"  {len(ident.free)} parameters free, {ident.basis.shape[1]} gauge-free combinations estimated; "
            f"condition number {ident.condition:.3g}")
    free, Nb = ident.free, ident.basis
    v1, it1, res = _fit(prob, v0, free, Nb, "cauchy", 1.0, max_iterations, log, "stage 1 (Cauchy)")
    r1 = prob.residual(v1)
    per_edge = edge_rms(obs, r1)
    rejected = sorted(k for k, v in per_edge.items() if v > reject_px)
    used = obs
    it2 = 0
    v = v1
    keep = np.ones(len(r0), dtype=bool)
    if rejected:
        bad = {(c * 4 + i) * 2 + j for c, i, j in rejected}
        keep = ~np.isin((obs.config * 4 + obs.leg) * 2 + obs.edge, list(bad))
        if log:
            log(f"  {len(rejected)} edges over {reject_px:g} px RMS dropped (configuration, leg, edge): "
                + ", ".join(f"({c + 1}, {i + 1}, {j + 1})" for c, i, j in rejected))
        used = Observations(obs.q_read, obs.points[keep], obs.config[keep], obs.leg[keep], obs.edge[keep],
                            obs.X_true, obs.meta)
        try:
            check_data(used, min_configs=min_configs)
        except CalibrationError as exc:
            raise CalibrationError(f"after dropping {len(rejected)} edges off by more than {reject_px:g} px: {exc}") \
                from None
    prob2 = Problem(used, model, estimate_k1=estimate_k1, fixed=fixed)
    prob2._X = prob._X.copy()
    if loss != "cauchy" or rejected:
        v, it2, res = _fit(prob2, v1, free, Nb, loss, f_scale, max_iterations, log, f"stage 2 ({loss})")
    # The linear gauge constraints hold P_i and b_i; the convention is stated on P_i1 and b_i1, which also
    # move with alpha_i: one exact change of frame (no image, no reading changes) puts the result in it.
    v = to_gauge(v, v0)
    r_used = prob2.residual(v)
    r_all = prob.residual(v)
    # Identifiability and standard deviations at the solution, from the points used
    Sf = SCALE[free]
    J = (prob2.jacobian(v, free) * Sf) @ Nb
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    dof = max(1, len(r_used) - J.shape[1])
    sigma2 = float(r_used @ r_used) / dof
    cov_xi = (Vt.T / (s * s)) @ Vt * sigma2
    T = Nb * Sf[:, None]  # d v[free] / d xi
    cov = T @ cov_xi @ T.T
    std = {NAMES[k]: float(math.sqrt(max(0.0, cov[j, j]))) for j, k in enumerate(free)}
    ident = Identifiability(free=free, basis=Nb, singular_values=s, unobservable=ident.unobservable,
                            condition=float(s[0] / s[-1]))
    params = params_from_vector(model, v)
    fixed_names = [NAMES[k] for k in range(NP) if k not in free]
    out = Solution(v=v, v0=v0, params=params, ident=ident, std=std, rms_before=_rms(r0), rms_after=_rms(r_used),
                   residual_before=r0, residual_after=r_all, iterations=it1 + it2,
                   seconds=time.perf_counter() - t0, cost=float(res.cost), status=str(res.message),
                   fixed=fixed_names, num_points=int(keep.sum()), num_configs=obs.num_configs,
                   rejected=[[c + 1, i + 1, j + 1] for c, i, j in rejected], used=keep)
    if log:
        log(f"residual after: {out.rms_after:.4f} px RMS over the points used ({out.iterations} iterations, "
            f"{out.seconds:.1f} s)")
    return out


def outlier_edges(obs: Observations, params: Par4Params, reject_px: float = 1.0) -> np.ndarray:
    """(N,) bool: points of the edges whose RMS residual under ``params`` exceeds ``reject_px`` (the
    rule of :func:`solve`: under a calibrated model these are edges tracked on the wrong bar)."""
    prob = Problem(obs, params)
    r = prob.residual(prob.v0)
    bad = [(c * 4 + i) * 2 + j for (c, i, j), v in edge_rms(obs, r).items() if v > reject_px]
    return np.isin((obs.config * 4 + obs.leg) * 2 + obs.edge, bad)


def residual_stats(obs: Observations, params: Par4Params, exclude: np.ndarray | None = None) -> dict[str, Any]:
    """Residuals of the observations under ``params``: RMS over points [px], and per edge the RMS
    over its segment of the distance between the line fitted to its points and the predicted line
    (the line error, what the tracker's own accuracy is measured in). ``exclude`` (N,) bool: points
    left out (e.g. :func:`outlier_edges` of the calibrated model, for before and after alike)."""
    if exclude is not None and exclude.any():
        keep = ~exclude
        obs = Observations(obs.q_read, obs.points[keep], obs.config[keep], obs.leg[keep], obs.edge[keep],
                           obs.X_true, obs.meta)
    prob = Problem(obs, params)
    v = prob.v0
    r = prob.residual(v)
    n, _ = prob.normals(v[None])
    x = prob.points_undistorted(v[K1])
    o = obs
    line_err = []
    per_config = np.zeros(obs.num_configs)
    cnt = np.zeros(obs.num_configs)
    np.add.at(per_config, o.config, r * r)
    np.add.at(cnt, o.config, 1)
    key = o.config * 8 + o.leg * 2 + o.edge
    for kk in np.unique(key):
        sel = key == kk
        if sel.sum() < 2:
            continue
        # distance along the edge's points, fitted by a straight line in the point's position
        d = r[sel]
        pts = x[sel, :2] * np.array([prob.fx, prob.fy])
        centre = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
        t = (pts - centre) @ vt[0]
        A = np.stack((np.ones_like(t), t), axis=1)
        coef, *_ = np.linalg.lstsq(A, d, rcond=None)
        t0, t1 = t.min(), t.max()
        d0, d1 = coef[0] + coef[1] * t0, coef[0] + coef[1] * t1
        line_err.append(math.sqrt((d0 * d0 + d0 * d1 + d1 * d1) / 3.0))
    le = np.array(line_err)
    return {"point_rms_px": _rms(r), "line_rms_px": float(np.sqrt(np.mean(le * le))) if len(le) else math.nan,
            "line_max_px": float(le.max()) if len(le) else math.nan,
            "per_config_rms_px": np.sqrt(per_config / np.maximum(cnt, 1)).tolist(), "residuals": r}


def ideal_observations(world: Par4Params, model: Par4Params, q_model: np.ndarray, points_per_edge: int = 10,
                       noise_px: float = 0.0, seed: int = 0) -> Observations:
    """Edge points exactly on the world's silhouettes (no image): the robot commanded to the joint
    angles ``q_model`` (M, 4) as the model reads them (encoders q_read = q_model - dq_model), its
    true joints q_read + dq_world, its pose by the world's FGM; ``points_per_edge`` points spread
    over the segment between the axis ends' images on each edge line, distorted by the world's lens,
    plus Gaussian noise ``noise_px``. Legs not in the image are left out."""
    from .camera import CameraModel
    from .distortion import distort
    from .lines import model_edges

    rng = np.random.default_rng(seed)
    cam = CameraModel(world.camera)
    K = world.camera.K
    qs, pts, cfg, legs, edges, Xs = [], [], [], [], [], []
    X = world.start_pose
    for k, qm in enumerate(np.asarray(q_model, dtype=float)):
        q_read = model.encoders_from_joints(qm)
        q_true = world.joints_from_encoders(q_read)
        X = fgm(world.robot, q_true, X)
        e = model_edges(world, q_true, X, cam)
        qs.append(q_read)
        Xs.append(X)
        t = np.linspace(0.05, 0.95, points_per_edge)
        for i in range(4):
            if not e.visible[i]:
                continue
            a, b = e.A_c[i] / e.A_c[i, 2], e.B_c[i] / e.B_c[i, 2]
            for j in range(2):
                n = e.n_c[i, j]
                seg = a[None, :2] + t[:, None] * (b - a)[None, :2]  # axis points (normalised)
                nn = n[:2] / np.dot(n[:2], n[:2])
                foot = seg - ((seg @ n[:2]) + n[2])[:, None] * nn  # on the edge line
                xd = distort(foot, world.camera.D)
                uv = xd @ K[:2, :2].T + K[:2, 2]
                if noise_px > 0:
                    uv = uv + rng.normal(0.0, noise_px, uv.shape)
                inside = cam.in_image(uv)
                pts.append(uv[inside])
                m = int(inside.sum())
                cfg += [k] * m
                legs += [i] * m
                edges += [j] * m
    return Observations(q_read=np.array(qs), points=np.concatenate(pts) if pts else np.zeros((0, 2)),
                        config=np.array(cfg, dtype=int), leg=np.array(legs, dtype=int),
                        edge=np.array(edges, dtype=int), X_true=np.array(Xs),
                        meta={"source": "ideal", "noise_px": noise_px})


def calibration_header(sol: Solution, data_file: str, model_file: str) -> str:
    """The comment block that opens a calibrated parameter file: how it was made."""
    held = ", ".join(sol.fixed) or "none"
    unobs = ", ".join(u["fixed"] for u in sol.ident.unobservable) or "none"
    return "\n".join([
        "# Par4 model calibrated from leg edges by `par4 calibrate solve` (par4_description.calibration).",
        f"# Data: {data_file} ({sol.num_configs} configurations, {sol.num_points} edge points);",
        f"# start model: {model_file}.",
        "# Least squares on the image distance [px] of the detected edge points to the predicted silhouette",
        f"# lines (scipy least_squares, trf; Cauchy, then edges over 1 px dropped ({len(sol.rejected)}), then Huber):",
        f"# RMS {sol.rms_before:.4f} px before, {sol.rms_after:.4f} px after,",
        f"# {sol.iterations} iterations, {sol.seconds:.1f} s; condition number {sol.ident.condition:.3g}.",
        "# Gauge: F_b and C4 placed so that the centroid and mean azimuth of the observed legs' motor points and",
        "# the centroid of their nacelle points are those of the start model.",
        f"# Held at the start model's values: {held}",
        f"#   of which not observable from the edges (reported, not estimated): {unobs}.",
        f"# Made {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.",
        "",
    ])


def write_calibrated(path: str | Path, sol: Solution, header: str) -> Path:
    """Write the calibrated parameters as a parameter file under ``header`` (load_params reads it)."""
    import yaml

    p = Path(path)
    body = yaml.safe_dump(params_to_dict(sol.params), sort_keys=False, default_flow_style=None, width=120)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(header + body, encoding="utf-8")
    tmp.replace(p)
    return p
