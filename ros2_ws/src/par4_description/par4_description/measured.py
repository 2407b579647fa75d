"""Leg geometry from the joints and the measured edges, batched over the four legs (seed eqs. 5-6, 19-22).

These are the per-cycle quantities of the control law written as a few matmuls and a loop over four
floats, because numpy's per-call cost dominates at this size. Their plain references, which the
tests hold them equal to, are:

- :func:`arm_terms`: :func:`par4_description.geometry.arm_frames` and
  :func:`par4_description.geometry.arm_ends` (A_i1 = A_i - (H_i/2) z_pi, taken to F_c);
- :func:`measured_legs`: :func:`par4_description.lines.leg_direction_from_edges` for u_i,
  :func:`par4_description.interaction.x_e_from_measurements` for x_e, C4, C1, and
  :func:`par4_description.geometry.leg_ends` at the measured nacelle for the closure of each chain;
- :func:`closure_vectors`: the same closures as vectors, for many sets of normals at once (the
  closure's noise, :func:`par4_description.fit_noise.closure_sigma`), held equal to
  :func:`measured_legs`' magnitudes by the tests.

Vectors named ``*_b`` are in F_b, ``*_c`` in F_c. Nothing here checks its inputs' shapes: the callers
(the servo's checks) have.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ._arrays import skew_of

if TYPE_CHECKING:
    from .params import Par4Params

__all__ = ["ArmTerms", "MeasuredLegs", "arm_terms", "measured_legs", "closure_vectors"]

_ONES3 = np.ones(3)
# Placeholder unit normals for a leg without both edges (u = -z): its direction is replaced below.
_SAFE_PAIR = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class ArmTerms(NamedTuple):
    """The arms at the joints q (4,) [rad]: l_x_b (4, 3) l_i x_pi and y_b (4, 3) y_pi in F_b
    (seed Sec. II), A_c (4, 3) the axis points A_i1 = P_i - (H_i/2) z_pi + l_i x_pi in F_c [m] (eq. 5)."""

    q: np.ndarray
    l_x_b: np.ndarray
    y_b: np.ndarray
    A_c: np.ndarray


class MeasuredLegs(NamedTuple):
    """Leg geometry from the joints and the edges (measurements only, the FGM is never used).

    u_c, u_b (4, 3): leg directions in F_c, F_b (for a leg not ``measured``, the direction its ball
    joint implies given the measured nacelle); x_e (3,), C4 (3,), C1 (3,) in F_b (seed eqs. 19-22);
    measured (4,) bool: u_i from the leg's two edges; closure (4 floats) [m]: |A_i1 B_i1(q, nacelle) - L_i u_i|
    for a measured leg, ||A_i1 B_i1| - L_i| otherwise (seed eq. 6), worst_closure its largest (NaN
    when one is). NaN x_e: C1 and C4 coincide; non-finite u: parallel edges.
    """

    u_c: np.ndarray
    u_b: np.ndarray
    x_e: np.ndarray
    C4: np.ndarray
    C1: np.ndarray
    measured: np.ndarray
    closure: tuple[float, float, float, float]
    worst_closure: float


_ALL_MEASURED = np.ones(4, dtype=bool)
_ALL_MEASURED.flags.writeable = False
@functools.lru_cache(maxsize=16)
def _constants(params: Par4Params) -> tuple:
    """Per-parameters constants: arm basis (4, 2, 9) with [cos q_i, sin q_i] @ basis[i] =
    (l_i x_pi, y_pi, l_i cRb x_pi); A0_c (4, 3) = cRb (P_i - (H_i/2) z_pi) + ctb; L_i (4, 1);
    P_i - b_i (4, 3); eps_i h (list)."""
    robot, cam = params.robot, params.camera
    rad, mz = robot.radial, np.array([0.0, 0.0, -1.0])
    basis = np.zeros((4, 2, 9))
    basis[:, 0, 0:3], basis[:, 1, 0:3] = rad, mz  # x_p = cos q rad + sin q (-z)
    basis[:, 0, 3:6], basis[:, 1, 3:6] = mz, -rad  # y_p = cos q (-z) - sin q rad
    basis[:, :, 0:3] *= robot.arm_lengths[:, None, None]
    basis[:, :, 6:9] = basis[:, :, 0:3] @ cam.cRb.T
    A0_c = (robot.P - (0.5 * robot.parallelogram_widths)[:, None] * robot.z_p) @ cam.cRb.T + cam.ctb
    return basis, A0_c, robot.forearm_lengths[:, None].copy(), robot.P - robot.b, robot.eps_h.tolist()


def arm_terms(params: Par4Params, q: np.ndarray) -> ArmTerms:
    """The arms at q (4,) [rad], batched (seed Sec. II, eq. 5): -> :class:`ArmTerms`."""
    basis, A0_c, _, _, _ = _constants(params)
    cs = np.empty((4, 1, 2))
    np.cos(q, out=cs[:, 0, 0])
    np.sin(q, out=cs[:, 0, 1])
    xy = (cs @ basis)[:, 0]  # (4, 9): l x_p, y_p, l cRb x_p
    return ArmTerms(q, xy[:, 0:3], xy[:, 3:6], A0_c + xy[:, 6:9])


def measured_legs(params: Par4Params, arms: ArmTerms, n_c: np.ndarray, measured: np.ndarray | None = None
                  ) -> MeasuredLegs:
    """Leg geometry from the arms at q and the camera edge normals n_c (4, 2, 3) (seed eqs. 6, 19-22).

    u_i = -(n^1 x n^2) / |n^1 x n^2| (the labels of seed eq. 3) for the legs ``measured`` (4,) bool
    (None: all four; legs 1 and 4 must be, they give the nacelle); C_k = P_i + l_i x_pi + L_i u_i - b_i
    (k = 1 from leg 1, k = 4 from leg 4), x_e = (C1 - C4) x z_e / |...|; the ball joint of leg i at
    the measured nacelle, C4 + eps_i h y_e + b_i, closes the chain with the residual
    |C4 + eps_i h y_e - (P_i + l_i x_pi + L_i u_i - b_i)| (the parallelogram offsets cancel).
    -> :class:`MeasuredLegs`.
    """
    _, _, fore, P_minus_b, eps_h = _constants(params)
    cRb = params.camera.cRb
    all_legs = measured is None
    n = n_c if all_legs else np.where(measured[:, None, None], n_c, _SAFE_PAIR)
    m = (skew_of(n[:, 1]) @ n[:, 0, :, None])[..., 0]  # n^2 x n^1 = -(n^1 x n^2), exactly
    u_c = m / np.sqrt((m * m) @ _ONES3)[:, None]
    u_b = u_c @ cRb
    base = P_minus_b + arms.l_x_b  # P_i + l_i x_pi - b_i
    B_arr = base + fore * u_b  # C1 row 0, C4 row 3 when the legs close
    B = B_arr.tolist()
    c1x, c1y, _ = B[0]
    c4x, c4y, c4z = B[3]
    d0, d1 = c1x - c4x, c1y - c4y
    h = math.sqrt(d1 * d1 + d0 * d0)
    ex, ey = (d1 / h, -d0 / h) if h > 0.0 else (math.nan, math.nan)
    closure = [0.0] * 4  # r = C4 + eps h y_e - B for a measured leg, y_e = (-ey, ex, 0)
    if all_legs:
        for i, ((bx, by, bz), eh) in enumerate(zip(B, eps_h, strict=True)):
            rx, ry, rz = c4x - eh * ey - bx, c4y + eh * ex - by, c4z - bz
            closure[i] = math.sqrt(rx * rx + ry * ry + rz * rz)
        ok = _ALL_MEASURED
    else:
        ok = np.asarray(measured, dtype=bool)
        L = fore[:, 0].tolist()
        implied = u_b.copy()
        for i, ((bx, by, bz), (px, py, pz), eh) in enumerate(zip(B, base.tolist(), eps_h, strict=True)):
            if ok[i]:
                rx, ry, rz = c4x - eh * ey - bx, c4y + eh * ex - by, c4z - bz
                closure[i] = math.sqrt(rx * rx + ry * ry + rz * rz)
            else:  # A_i1 B_i1 the joints and the measured nacelle imply: only its length is checked
                dx, dy, dz = c4x - eh * ey - px, c4y + eh * ex - py, c4z - pz
                length = math.sqrt(dx * dx + dy * dy + dz * dz)
                if length > 0.0:
                    closure[i] = abs(length - L[i])
                    implied[i] = (dx / length, dy / length, dz / length)
                else:
                    closure[i], implied[i] = math.nan, (math.nan,) * 3
        u_b = implied
        u_c = u_b @ cRb.T
    c0, c1, c2, c3 = closure
    worst = max(c0, c1, c2, c3) if c0 == c0 and c1 == c1 and c2 == c2 and c3 == c3 else math.nan  # NaN: c != c
    return MeasuredLegs(u_c, u_b, np.array([ex, ey, 0.0]), B_arr[3], B_arr[0], ok, tuple(closure), worst)


def closure_vectors(params: Par4Params, arms: ArmTerms, n_c: np.ndarray, measured: np.ndarray | None = None
                    ) -> np.ndarray:
    """The closure of each chain as a vector [m], for normals n_c (..., 4, 2, 3) -> (..., 4, 3).

    A measured leg: C4 + eps_i h y_e - (P_i + l_i x_pi + L_i u_i - b_i) (:func:`measured_legs`);
    one not ``measured`` (None: all four; legs 1 and 4 must be): (|D| - L_i) D / |D| with
    D = C4 + eps_i h y_e - (P_i + l_i x_pi - b_i), the length mismatch along the chain it implies.
    Their magnitudes are :func:`measured_legs`' ``closure``; NaN where those are.
    """
    _, _, fore, P_minus_b, eps_h = _constants(params)
    ok = np.ones(4, dtype=bool) if measured is None else np.asarray(measured, dtype=bool)
    n = np.where(ok[:, None, None], np.asarray(n_c, dtype=float), _SAFE_PAIR)
    m = np.cross(n[..., 1, :], n[..., 0, :])  # n^2 x n^1 = -(n^1 x n^2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_b = (m / np.sqrt((m * m).sum(axis=-1, keepdims=True))) @ params.camera.cRb
        base = P_minus_b + arms.l_x_b  # P_i + l_i x_pi - b_i
        B = base + fore * u_b  # (..., 4, 3)
        d = B[..., 0, :2] - B[..., 3, :2]  # C1 - C4 in the base plane
        h = np.sqrt((d * d).sum(axis=-1))
        ex, ey = d[..., 1] / h, -d[..., 0] / h
        y_e = np.stack((-ey, ex, np.zeros_like(ex)), axis=-1)  # (..., 3)
        joint = B[..., 3:4, :] + np.asarray(eps_h)[:, None] * y_e[..., None, :]  # C4 + eps_i h y_e (..., 4, 3)
        D = joint - base
        length = np.sqrt((D * D).sum(axis=-1, keepdims=True))
        implied = (length - fore) * D / length
    return np.where(ok[:, None], joint - B, implied)
