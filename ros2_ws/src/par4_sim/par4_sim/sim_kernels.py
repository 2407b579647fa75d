"""The simulator's per-step forward geometric model as a compiled numba kernel.

:meth:`par4_sim.simulation.Simulation._fgm` solves the closure of the four chains at the new
joints, warm-started at the current pose, once per joint state (500 Hz): a few Newton steps on
4 x 4 systems, where numpy's per-call cost was most of the simulator's time per frame.
:func:`closure_newton` takes the same steps with the same floating-point operations (residual
f_i = (|B_i - A_i|^2 - L_i^2) / (2 L_i), seed eq. 6; Jacobian rows (B_i - A_i, -eps_i h (B_i - A_i) . x_e),
LAPACK's LU solve) and says whether they converged; the caller keeps the acceptance rule and the
library's checked ``fgm`` as the fallback. ``test_sim_kernels.py`` holds it against the numpy steps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["closure_newton"]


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
