"""The calibration's forward model, vectorised over a batch of parameter vectors and complex-safe (the
Jacobian is a complex step): arm ends, closures (seed eq. 6), edge normals (seed eq. 3), undistortion."""

from __future__ import annotations

import math

import numpy as np

from .parameters import IDX

EPS_LEG = np.array([1.0, 1.0, 0.0, 0.0])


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
