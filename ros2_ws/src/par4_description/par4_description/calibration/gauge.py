"""The calibration's gauge (par4_description.calibration, "Gauge"): the 7 linear constraints that fix
F_b and C4, the change of frame into a reference's gauge, and errors in the quantities the edges see."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..params import Par4Params, rpy_to_matrix
from .parameters import IDX, K1, NP, _leg, matrix_to_rpy, params_from_vector, vector_from_params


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
