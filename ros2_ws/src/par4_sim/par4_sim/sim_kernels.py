"""The simulator's per-step and per-frame geometry as compiled numba kernels.

Each is a few dozen operations on 4 legs or 17 cylinders, run at 250-500 Hz, where numpy's
per-call cost would be most of the simulator's time per frame; each takes the operations of the
numpy form it replaces, element by element, and its test holds it against that form
(``test_sim_kernels.py``, ``test_render_geometry_kernel.py``):

- :func:`closure_newton`: the Newton steps of :meth:`par4_sim.simulation.Simulation._fgm` (the
  closure of the four chains at the new joints, warm-started at the current pose: residual
  f_i = (|B_i - A_i|^2 - L_i^2) / (2 L_i), seed eq. 6; Jacobian rows (B_i - A_i,
  -eps_i h (B_i - A_i) . x_e); LAPACK's LU solve), saying whether they converged; the caller keeps the
  acceptance rule and the library's checked ``fgm`` as the fallback; :func:`arm_ends` its A_i;
- :func:`cylinder_outlines`: ``Renderer._cylinders`` (the pixel outline of each cylinder);
- :func:`solid_axes`: the segments of :func:`par4_sim.scene.robot_solids`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["closure_newton", "arm_ends", "cylinder_outlines", "solid_axes"]


@njit(cache=True, nogil=True, error_model="numpy")
def closure_newton(X0, A, b, eps_h, L, L2, inv_2L, max_steps):
    """Newton steps on the closure residual from X0 (4,): A (4, 3) arm ends A_i, b (4, 3) the nacelle
    offsets b_i, eps_h (4,) eps_i h, L, L2, inv_2L (4,) L_i, L_i^2, 1 / (2 L_i) [m].

    -> (X (4,), converged): converged when max |f_i| < 1e-12 m within ``max_steps`` steps; a
    non-finite step stops the iteration unconverged, a singular Jacobian raises LinAlgError.
    """
    X = X0.copy()
    d = np.empty((4, 3))
    f = np.empty(4)
    J = np.empty((4, 4))
    for _ in range(max_steps):
        c, s = math.cos(X[3]), math.sin(X[3])
        worst, nan = 0.0, False
        for i in range(4):
            for k in range(3):
                d[i, k] = X[k] + b[i, k] - A[i, k]
            d[i, 0] -= eps_h[i] * s
            d[i, 1] += eps_h[i] * c
            f[i] = ((d[i, 0] * d[i, 0] + d[i, 1] * d[i, 1] + d[i, 2] * d[i, 2]) - L2[i]) * inv_2L[i]
            a = abs(f[i])
            nan = nan or a != a
            worst = max(worst, a)
        if worst < 1e-12 and not nan:
            return X, True
        for i in range(4):
            J[i, 0], J[i, 1], J[i, 2] = d[i, 0], d[i, 1], d[i, 2]
            J[i, 3] = -eps_h[i] * (d[i, 0] * c + d[i, 1] * s)
            f[i] *= L[i]
        if not np.isfinite(J).all():
            return X, False
        step = np.linalg.solve(J, f)  # LinAlgError when singular, as numpy's
        finite = True
        for k in range(4):
            X[k] -= step[k]
            finite = finite and math.isfinite(X[k])
        if not finite:
            return X, False
    return X, False


@njit(cache=True, nogil=True, error_model="numpy")
def cylinder_outlines(ends_b, radius, cRb, ctb, K, K_inv):
    """Renderer._cylinders compiled: N cylinders (ends_b (N, 2, 3) in F_b, radius (N,)) seen by the
    camera (cRb, ctb, K, K_inv) -> lines (N, 4, 3) (edge 1, edge 2, end at A, end at B; pixel lines,
    interior negative), corners (N, 4, 2) (a1, b1, b2, a2), n_c (N, 2, 3) (seed eq. 3), valid (N,),
    z (N,) mean depth of the axis ends. The same operations as the numpy form, element by element."""
    N = ends_b.shape[0]
    lines = np.empty((N, 4, 3))
    corners = np.empty((N, 4, 2))
    n_c = np.empty((N, 2, 3))
    valid = np.empty(N, dtype=np.bool_)
    z = np.empty(N)
    e = np.empty((2, 3))
    pts = np.empty((4, 3))
    for i in range(N):
        for j in range(2):
            for k in range(3):
                e[j, k] = ((ends_b[i, j, 0] * cRb[k, 0] + ends_b[i, j, 1] * cRb[k, 1]) + ends_b[i, j, 2] * cRb[k, 2]) \
                    + ctb[k]
        a0, a1, a2 = e[0, 0], e[0, 1], e[0, 2]
        d0, d1, d2 = e[1, 0] - a0, e[1, 1] - a1, e[1, 2] - a2
        dn = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        u0, u1, u2 = d0 / dn, d1 / dn, d2 / dn
        # cylinder_edge_normals
        m0, m1, m2 = a1 * u2 - a2 * u1, a2 * u0 - a0 * u2, a0 * u1 - a1 * u0
        n = math.sqrt((m0 * m0 + m1 * m1) + m2 * m2)
        R = radius[i]
        ok = n > R * (1.0 + 1e-9)
        n_safe = n if ok else 1.0
        h0, h1, h2 = m0 / n_safe, m1 / n_safe, m2 / n_safe
        w0, w1, w2 = u1 * h2 - u2 * h1, u2 * h0 - u0 * h2, u0 * h1 - u1 * h0
        s = R / n_safe if ok else 0.0
        c = math.sqrt(max(1.0 - s * s, 0.0))
        cn0, cn1, cn2 = c * h0, c * h1, c * h2
        sw0, sw1, sw2 = s * w0, s * w1, s * w2
        n_c[i, 0, 0], n_c[i, 0, 1], n_c[i, 0, 2] = cn0 - sw0, cn1 - sw1, cn2 - sw2
        n_c[i, 1, 0], n_c[i, 1, 1], n_c[i, 1, 2] = -cn0 - sw0, -cn1 - sw1, -cn2 - sw2
        for k in range(3):
            rn0, rn1 = R * n_c[i, 0, k], R * n_c[i, 1, k]
            pts[0, k] = e[0, k] + rn0
            pts[1, k] = e[1, k] + rn0
            pts[2, k] = e[1, k] + rn1
            pts[3, k] = e[0, k] + rn1
        for p in range(4):
            ok = ok and pts[p, 2] > 1e-6
            hz = pts[p, 2]
            inv_z = hz if hz > 1e-9 else math.nan
            hx = (pts[p, 0] * K[0, 0] + pts[p, 1] * K[0, 1]) + pts[p, 2] * K[0, 2]
            hy = (pts[p, 0] * K[1, 0] + pts[p, 1] * K[1, 1]) + pts[p, 2] * K[1, 2]
            corners[i, p, 0] = hx / inv_z
            corners[i, p, 1] = hy / inv_z
        for j in range(2):
            q0 = (n_c[i, j, 0] * K_inv[0, 0] + n_c[i, j, 1] * K_inv[1, 0]) + n_c[i, j, 2] * K_inv[2, 0]
            q1 = (n_c[i, j, 0] * K_inv[0, 1] + n_c[i, j, 1] * K_inv[1, 1]) + n_c[i, j, 2] * K_inv[2, 1]
            q2 = (n_c[i, j, 0] * K_inv[0, 2] + n_c[i, j, 1] * K_inv[1, 2]) + n_c[i, j, 2] * K_inv[2, 2]
            hn = max(np.hypot(q0, q1), 1e-300)
            lines[i, j, 0], lines[i, j, 1], lines[i, j, 2] = q0 / hn, q1 / hn, q2 / hn
        for j, (pa, pb, inside) in enumerate(((0, 3, 1), (1, 2, 0))):
            px, py = corners[i, pa, 0], corners[i, pa, 1]
            qx, qy = corners[i, pb, 0], corners[i, pb, 1]
            l0, l1, l2 = py - qy, qx - px, px * qy - py * qx
            hn = max(np.hypot(l0, l1), 1e-300)
            l0, l1, l2 = l0 / hn, l1 / hn, l2 / hn
            side = (l0 * corners[i, inside, 0] + l1 * corners[i, inside, 1]) + l2
            if side > 0.0:
                l0, l1, l2 = -l0, -l1, -l2
            lines[i, 2 + j, 0], lines[i, 2 + j, 1], lines[i, 2 + j, 2] = l0, l1, l2
        for j in range(4):
            for k in range(3):
                ok = ok and math.isfinite(lines[i, j, k])
            for k in range(2):
                ok = ok and math.isfinite(corners[i, j, k])
        valid[i] = ok
        z[i] = 0.5 * (e[0, 2] + e[1, 2])
    return lines, corners, n_c, valid, z


@njit(cache=True, nogil=True, error_model="numpy")
def arm_ends(cq, sq, P, arm, ca, sa):
    """A_i = P_i + l_i x_pi(q_i) in F_b (seed eq. 5), x_pi = (cos q cos a, cos q sin a, -sin q), from
    cos q, sin q (4,) (numpy's, as the caller takes them), P (4, 3), l (4,), cos a, sin a (4,): the
    numpy form's operations element by element -> (4, 3)."""
    A = np.empty((4, 3))
    for i in range(4):
        A[i, 0] = P[i, 0] + arm[i] * (cq[i] * ca[i])
        A[i, 1] = P[i, 1] + arm[i] * (cq[i] * sa[i])
        A[i, 2] = P[i, 2] + arm[i] * (-sq[i])
    return A


@njit(cache=True, nogil=True, error_model="numpy")
def solid_axes(cq, sq, s_th, c_th, X, P, arm, radial, half, b, eh, rod_length, rod_drop):
    """:func:`par4_sim.scene.robot_solids`'s segments compiled: from cos q, sin q (4,), sin theta,
    cos theta (numpy's, as the caller takes them), X (4,), the robot's P, radial, half = (H_i/2) z_pi,
    b (4, 3), l, eps_i h (4,), the rod's length h and drop -> legs (4, 2, 2, 3) (A_ij, B_ij), arms
    (4, 2, 3) (P_i, A_i), crossbars (4, 2, 3) (A_i1, A_i2), rod (2, 3), C1 (3,) (seed eq. 5, model.md;
    par4_description.geometry.leg_ends' operations element by element)."""
    legs = np.empty((4, 2, 2, 3))
    arms = np.empty((4, 2, 3))
    crossbars = np.empty((4, 2, 3))
    y0, y1 = -s_th, c_th
    for i in range(4):
        x0 = cq[i] * radial[i, 0] + sq[i] * 0.0
        x1 = cq[i] * radial[i, 1] + sq[i] * 0.0
        x2 = cq[i] * radial[i, 2] + sq[i] * -1.0
        a0, a1, a2 = P[i, 0] + arm[i] * x0, P[i, 1] + arm[i] * x1, P[i, 2] + arm[i] * x2
        B0 = (X[0] + b[i, 0]) + eh[i] * y0
        B1 = (X[1] + b[i, 1]) + eh[i] * y1
        B2 = (X[2] + b[i, 2]) + eh[i] * 0.0
        arms[i, 0, 0], arms[i, 0, 1], arms[i, 0, 2] = P[i, 0], P[i, 1], P[i, 2]
        arms[i, 1, 0], arms[i, 1, 1], arms[i, 1, 2] = a0, a1, a2
        for j in range(2):
            sgn = -1.0 if j == 0 else 1.0
            o0, o1, o2 = sgn * half[i, 0], sgn * half[i, 1], sgn * half[i, 2]
            legs[i, j, 0, 0], legs[i, j, 0, 1], legs[i, j, 0, 2] = a0 + o0, a1 + o1, a2 + o2
            legs[i, j, 1, 0], legs[i, j, 1, 1], legs[i, j, 1, 2] = B0 + o0, B1 + o1, B2 + o2
            crossbars[i, j, 0], crossbars[i, j, 1], crossbars[i, j, 2] = a0 + o0, a1 + o1, a2 + o2
    c1 = np.empty(3)
    c1[0] = X[0] + rod_length * -s_th
    c1[1] = X[1] + rod_length * c_th
    c1[2] = X[2] + rod_length * 0.0
    rod = np.empty((2, 3))
    rod[0, 0], rod[0, 1], rod[0, 2] = X[0] - 0.0, X[1] - 0.0, X[2] - rod_drop
    rod[1, 0], rod[1, 1], rod[1, 2] = c1[0] - 0.0, c1[1] - 0.0, c1[2] - rod_drop
    return legs, arms, crossbars, rod, c1
