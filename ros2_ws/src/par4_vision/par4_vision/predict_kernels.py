"""The prediction's per-image arithmetic as compiled numba kernels (no rclpy).

:class:`par4_vision.prediction.PosePredictor` runs once per image: a warm-started forward geometric
model, then the model's edges at the pose. Both are a few dozen operations on 4 legs, where numpy's
and Python's per-call cost would be most of the prediction's time.

- :func:`fgm_newton`: the Newton steps of :func:`par4_description.geometry.fgm` (same residual and
  Jacobian, seed eqs. 6 and 13, same stopping rule). It only finds the root; the library's ``fgm``,
  started at that root (which it accepts at its first residual), keeps every check (branch, working
  mode) and every error. An iteration the kernel cannot finish plainly (singular or ill-conditioned
  Jacobian, non-finite, growing or leaving residual) is left to the library from the first guess.
- :func:`joint_errors`: the tracker's check of its edges against the joints
  (:func:`par4_vision.consistency.joint_consistency` on :func:`~par4_vision.consistency.camera_normals`).
- :func:`edges_at_pose`: ``PosePredictor._from_pose`` (seed eqs. 1-5 with the camera-frame constants
  folded in), the same operations in the same order as its numpy form.

``test_predict_kernels.py`` holds both against the library and the numpy form.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["fgm_newton", "edges_at_pose", "joint_errors"]

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def fgm_newton(base, eh, fore2, half_inv, inv_fore, X0, tol, max_iter, reach2):
    """Newton on f_i = (|B_i - A_i|^2 - L_i^2) / (2 L_i), B_i - A_i = (x, y, z) + eps_i h y_e + base_i.

    base (4, 3) b_i - A_i, eh (4,) eps_i h, fore2, half_inv, inv_fore (4,) L_i^2, 1 / (2 L_i), 1 / L_i,
    X0 (4,) -> (X (4,), ok): ok when max |f| < tol within max_iter steps with none of the library's
    failure conditions met on the way (else X is meaningless: ask the library).
    """
    x, y, z, th = X0[0], X0[1], X0[2], X0[3]
    J = np.empty((4, 4))
    f = np.empty(4)
    best = math.inf
    growing = 0
    for it in range(max_iter + 1):
        c, s = math.cos(th), math.sin(th)
        res = 0.0
        for i in range(4):
            dx = x + base[i, 0] - eh[i] * s
            dy = y + base[i, 1] + eh[i] * c
            dz = z + base[i, 2]
            f[i] = (dx * dx + dy * dy + dz * dz - fore2[i]) * half_inv[i]
            g = inv_fore[i]
            J[i, 0], J[i, 1], J[i, 2] = dx * g, dy * g, dz * g
            J[i, 3] = -eh[i] * (dx * c + dy * s) * g
            if not math.isfinite(f[i]):
                return X0, False
            res = max(res, abs(f[i]))
        if res < tol:
            return np.array((x, y, z, th)), True
        if it == max_iter:
            return X0, False
        if res < best:
            best, growing = res, 0
        else:
            growing += 1
            if growing >= 5:
                return X0, False
        J_inv = np.linalg.inv(J)  # LinAlgError when singular: the caller asks the library
        fro = 0.0
        jj = 0.0
        for a in range(4):
            for b in range(4):
                fro += J_inv[a, b] * J_inv[a, b]
                jj += J[a, b] * J[a, b]
        if not fro * jj < 1e24:  # the library decides by the 2-norm condition number
            return X0, False
        step0 = J_inv[0, 0] * f[0] + J_inv[0, 1] * f[1] + J_inv[0, 2] * f[2] + J_inv[0, 3] * f[3]
        step1 = J_inv[1, 0] * f[0] + J_inv[1, 1] * f[1] + J_inv[1, 2] * f[2] + J_inv[1, 3] * f[3]
        step2 = J_inv[2, 0] * f[0] + J_inv[2, 1] * f[1] + J_inv[2, 2] * f[2] + J_inv[2, 3] * f[3]
        step3 = J_inv[3, 0] * f[0] + J_inv[3, 1] * f[1] + J_inv[3, 2] * f[2] + J_inv[3, 3] * f[3]
        x, y, z, th = x - step0, y - step1, z - step2, th - step3
        if x * x + y * y + z * z > reach2:
            return X0, False
    return X0, False


@njit(**_JIT)
def _cross3(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(**_JIT)
def edges_at_pose(q, X, A0, rad, ez, cRb, B0, eh, R, K_inv, KT):
    """The predicted edges at joints q (4,) and pose X (4,) (PosePredictor's constants: A0, rad, ez,
    B0 (4, 3), eh (4,), cRb (3, 3), K_inv, KT (3, 3), R [m]) -> (p_n (4, 2, 3), pixels of the axis
    ends (4, 2, 2), in_front (4,), axis ends in F_c (4, 2, 3), ok): ok False when an axis passes
    within R of the camera centre (no edges: the caller raises through the library)."""
    th = X[3]
    ends = np.empty((4, 2, 3))
    ye0, ye1 = -math.sin(th), math.cos(th)
    t = np.empty(3)
    y_c = np.empty(3)
    for k in range(3):
        t[k] = (cRb[k, 0] * X[0] + cRb[k, 1] * X[1]) + cRb[k, 2] * X[2]
        y_c[k] = (cRb[k, 0] * ye0 + cRb[k, 1] * ye1) + cRb[k, 2] * 0.0
    n_c = np.empty((4, 2, 3))
    ok = True
    for i in range(4):
        cq, sq = math.cos(q[i]), math.sin(q[i])
        for k in range(3):
            ends[i, 0, k] = (A0[i, k] + cq * rad[i, k]) - sq * ez[i, k]
            ends[i, 1, k] = (B0[i, k] + t[k]) + eh[i] * y_c[k]
        a0, a1, a2 = ends[i, 0, 0], ends[i, 0, 1], ends[i, 0, 2]
        d0, d1, d2 = ends[i, 1, 0] - a0, ends[i, 1, 1] - a1, ends[i, 1, 2] - a2
        m0, m1, m2 = _cross3(a0, a1, a2, d0, d1, d2)
        mm = (m0 * m0 + m1 * m1) + m2 * m2
        dd = (d0 * d0 + d1 * d1) + d2 * d2
        n2 = mm / dd
        if not n2 > R * R:
            ok = False
            continue
        inv_m = 1.0 / math.sqrt(mm)
        cn = math.sqrt(n2 - R * R) * inv_m
        sw = R * inv_m / math.sqrt(dd)
        w0, w1, w2 = _cross3(d0, d1, d2, m0, m1, m2)
        c0, c1, c2 = cn * m0, cn * m1, cn * m2
        s0, s1, s2 = sw * w0, sw * w1, sw * w2
        n_c[i, 0, 0], n_c[i, 0, 1], n_c[i, 0, 2] = c0 - s0, c1 - s1, c2 - s2
        n_c[i, 1, 0], n_c[i, 1, 1], n_c[i, 1, 2] = -c0 - s0, -c1 - s1, -c2 - s2
    p = np.empty((4, 2, 3))
    px = np.zeros((4, 2, 2))
    front = np.empty(4, dtype=np.bool_)
    for i in range(4):
        front[i] = True
        for j in range(2):
            for k in range(3):
                p[i, j, k] = (n_c[i, j, 0] * K_inv[0, k] + n_c[i, j, 1] * K_inv[1, k]) + n_c[i, j, 2] * K_inv[2, k]
            norm = math.sqrt((p[i, j, 0] * p[i, j, 0] + p[i, j, 1] * p[i, j, 1]) + p[i, j, 2] * p[i, j, 2])
            for k in range(3):
                p[i, j, k] /= norm
            h0 = (ends[i, j, 0] * KT[0, 0] + ends[i, j, 1] * KT[1, 0]) + ends[i, j, 2] * KT[2, 0]
            h1 = (ends[i, j, 0] * KT[0, 1] + ends[i, j, 1] * KT[1, 1]) + ends[i, j, 2] * KT[2, 1]
            h2 = (ends[i, j, 0] * KT[0, 2] + ends[i, j, 1] * KT[1, 2]) + ends[i, j, 2] * KT[2, 2]
            fr = ends[i, j, 2] > 0.0
            front[i] = front[i] and fr
            inv = 1.0 / (h2 if fr else 1.0)
            u, v = h0 * inv, h1 * inv
            if fr and math.isfinite(u):  # 0 behind the camera, as predict_from_pose
                px[i, j, 0] = u
            if fr and math.isfinite(v):
                px[i, j, 1] = v
    return p, px, front, ends, ok


@njit(**_JIT)
def joint_errors(lines, K, axis_ends, radius, legs):
    """:func:`par4_vision.consistency.joint_consistency` of the legs ``legs`` (4,) bool, from the
    tracker's pixel lines (4, 2, 3) (camera normals c_n = K^T p_n / |K^T p_n|, seed eq. 2) and the
    prediction's axis ends (4, 2, 3) in F_c: -> arm_error (4,), closure_error (4,) [m] (NaN for the
    other legs)."""
    arm = np.full(4, np.nan)
    closure = np.full(4, np.nan)
    c = np.empty((2, 3))
    for i in range(4):
        if not legs[i]:
            continue
        for j in range(2):
            for k in range(3):
                c[j, k] = (lines[i, j, 0] * K[0, k] + lines[i, j, 1] * K[1, k]) + lines[i, j, 2] * K[2, k]
            norm = max(math.sqrt((c[j, 0] * c[j, 0] + c[j, 1] * c[j, 1]) + c[j, 2] * c[j, 2]), 1e-300)
            for k in range(3):
                c[j, k] /= norm
        a0, a1, a2 = axis_ends[i, 0, 0], axis_ends[i, 0, 1], axis_ends[i, 0, 2]
        e1 = abs(((a0 * c[0, 0] + a1 * c[0, 1]) + a2 * c[0, 2]) + radius)
        e2 = abs(((a0 * c[1, 0] + a1 * c[1, 1]) + a2 * c[1, 2]) + radius)
        arm[i] = math.nan if e1 != e1 or e2 != e2 else max(e1, e2)  # NaN propagates, as numpy's max
        m0, m1, m2 = _cross3(c[0, 0], c[0, 1], c[0, 2], c[1, 0], c[1, 1], c[1, 2])
        mn = math.sqrt((m0 * m0 + m1 * m1) + m2 * m2)
        u0, u1, u2 = -m0 / mn, -m1 / mn, -m2 / mn
        d0, d1, d2 = axis_ends[i, 1, 0] - a0, axis_ends[i, 1, 1] - a1, axis_ends[i, 1, 2] - a2
        length = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        r0, r1, r2 = length * u0 - d0, length * u1 - d1, length * u2 - d2
        closure[i] = math.sqrt((r0 * r0 + r1 * r1) + r2 * r2)
    return arm, closure
