"""How much of ||e|| the image noise explains: the spread of each measured edge normal (no ROS).

Noise model: :mod:`par4_description.fit_noise` (the closure checks use it too), each edge's n
samples spread evenly over a fraction ``span`` of the leg's image (between the projections of
A_i1 and B_i1 = A_i1 + L u_i, seed eqs. 5-6): var(phi) about the samples' centre and var(d) from
the fit's RMS residual, the pixel line moving by dp/dphi and dp/dd. The camera normal
c_n = K^T p / |K^T p| (seed eq. 2) moves by dc_n = (I - c_n c_n^T) K^T dp / |K^T p|, so

    E |dc_n|^2 = var(phi) |dc_n/dphi|^2 + var(d) |dc_n/dd|^2.

This spread is the tracker's error against the true line, random or not: on noise-free renders
the lines differ from the model's by an RMS of 1.1e-4 to 1.1e-3 per pose against a predicted
2.1e-4 to 4.5e-4 (11 random poses), and with image noise sigma 8 two frames of the same pose
differ by ||e_c|| = 2.1e-3 against a predicted 2.0e-3 (the general scenario's goal).

The floor of ||e_c|| near the goal (:func:`expected_error_floor`) has two parts. The random part
changes from frame to frame: per edge, half the squared change of c_n between consecutive frames
(its median over a window / ln 2: exact for an isotropic 2-D Gaussian, low by at most a third
when one direction dominates), measured by the monitor. The deterministic part (sub-pixel
rendering and sampling effects) is common to s and s* when s* was taken from an image at the
goal and cancels there but for a share ``bias_share`` of it. Its default, 0.025, is measured: in
noise-free lockstep runs through images, runs that ended within 0.1 mm / 0.01 deg of the goal
stopped at ||e_c|| of 0.015-0.038 times the fit-spread floor below (share 1), runs that missed it at
0.074-0.107 times (one at 0.035 missed by 0.006 deg); with the default factor 2 the limit is 0.05
times. For a small dc_n orthogonal to c_n,
|e_ij| = |s_ij x s*_ij| = |dc_n| (seed eq. 43), so

    floor^2 = sum_ij (1 + g) (sigma_t,ij^2 + (bias_share sigma_ij)^2)

over the edges used, g = 1 when s* was measured in an image (counted with the same spread: an
upper bound when it was averaged over several frames), g = 0 and bias_share 1 when it came from
the model (nothing cancels).

A third part is the tracker's roughness: noise-free, the lines are not a smooth function of the
pose at the 1e-5 rad level (sites crossing contrast and Tukey thresholds, site rows following the
prediction), so r = c_n - (the smooth function of the pose) differs between the pose where the
servo stops and the goal by about the spread of r over nearby poses, and it does not cancel
between s and s*. The monitor measures it online (:func:`roughness`): per edge, the RMS of the
part of c_n that is not affine in the joints q over the last two windows (an affine fit of the
24 components on [1, q]; the motion, a smooth model error and a constant bias are absorbed by
it), less the random part sigma_t^2 that the same residual contains. With rho_ij that RMS times
``roughness_share``,

    floor^2 = sum_ij (1 + g) (sigma_t,ij^2 + (bias_share sigma_ij)^2 + rho_ij^2).
"""

from __future__ import annotations

import math

import numpy as np

from par4_description.fit_noise import fit_variances, line_steps, unit_lines
from par4_description.params import Par4Params

from .features import leg_geometry

__all__ = ["edge_normal_sigma", "normal_sigma", "expected_error_floor", "roughness"]


def edge_normal_sigma(params: Par4Params, q: np.ndarray, n_c: np.ndarray, n_p: np.ndarray, valid: np.ndarray,
                      residual: np.ndarray, num_samples: np.ndarray, span: float = 0.8) -> np.ndarray | None:
    """RMS error of each camera edge normal explained by its fit (module docstring): -> (4, 2) or None.

    q (4,) [rad]; n_c, n_p (4, 2, 3) normals; valid (4, 2); residual (4, 2) RMS fit residual [px];
    num_samples (4, 2) points kept; span: fraction of the leg's image length the points cover.
    Edges not valid, or with fewer than 3 points, get 0. None when the leg geometry cannot be
    computed from the edges and joints (then nothing is known about the noise).
    """
    geom, _, _ = leg_geometry(params, q, n_c, valid)
    if geom is None:
        return None
    return normal_sigma(params, geom.A_c, geom.u_c, n_p, valid, residual, num_samples, span)


def normal_sigma(params: Par4Params, A_c: np.ndarray, u_c: np.ndarray, n_p: np.ndarray, valid: np.ndarray,
                 residual: np.ndarray, num_samples: np.ndarray, span: float = 0.8) -> np.ndarray | None:
    """:func:`edge_normal_sigma` at a known leg geometry: A_c (4, 3) the axis points A_i1, u_c (4, 3)
    the leg directions in F_c. None when a leg's ends are not in front of the camera."""
    K = params.camera.K
    L = params.robot.forearm_length
    ends = np.stack((A_c, A_c + L * u_c), axis=1)  # (4, 2 ends, 3) in F_c
    if not (ends[..., 2] > 0.0).all():
        return None
    pix = ends @ K.T
    pix = pix[..., :2] / pix[..., 2:3]  # (4, 2, 2) [px]
    length = span * np.linalg.norm(pix[:, 1] - pix[:, 0], axis=1)  # (4,)
    centre = pix.mean(axis=1)  # (4, 2)
    n = np.asarray(num_samples, dtype=float)
    r = np.asarray(residual, dtype=float)
    ok = np.asarray(valid, dtype=bool) & (n >= 3) & np.isfinite(r) & (length[:, None] > 0.0)
    var_phi, var_d = fit_variances(np.where(ok, r, 0.0), np.where(ok, n, 3.0), np.where(ok, length[:, None], 1.0))
    p = unit_lines(n_p)
    d_phi, d_off = line_steps(p, np.repeat(centre[:, None], 2, axis=1))
    kp = p @ K  # K^T p
    norm = np.sqrt((kp * kp).sum(axis=-1, keepdims=True))
    norm = np.where(ok[..., None], norm, 1.0)  # an edge not valid may have a zero normal
    c = kp / norm

    def moved(dp: np.ndarray) -> np.ndarray:  # |dc_n|^2 = |(I - c c^T) K^T dp|^2 / |K^T p|^2
        v = dp @ K
        v = (v - c * (c * v).sum(axis=-1, keepdims=True)) / norm
        return (v * v).sum(axis=-1)

    return np.where(ok, np.sqrt(var_phi * moved(d_phi) + var_d * moved(d_off)), 0.0)


def expected_error_floor(sigma_t: np.ndarray, sigma: np.ndarray, used: np.ndarray, goal_measured: bool,
                         bias_share: float, rough: np.ndarray | None = None) -> float:
    """The ||e_c|| the image explains near the goal (module docstring): sigma_t (4, 2) random part,
    sigma (4, 2) fit spread (:func:`edge_normal_sigma`), used (4, 2), rough (4, 2) the tracker's
    roughness rho (:func:`roughness`, already times its share; None: 0)."""
    share = bias_share if goal_measured else 1.0
    var = sigma_t * sigma_t + (share * sigma) ** 2
    if rough is not None:
        var = var + rough * rough
    var = np.where(used, var, 0.0)
    return math.sqrt(float(np.nansum(var)) * (2.0 if goal_measured else 1.0))


def roughness(q: np.ndarray, n_c: np.ndarray, sigma_t: np.ndarray | None = None, min_dof: int = 10,
              q_resolution: float = 1e-9) -> np.ndarray:
    """Per edge, the RMS part of the measured normals that is not affine in the joints (module
    docstring): -> (4, 2) rho [unit normal, ~rad], 0 where unknown.

    q (n, 4) [rad] and n_c (n, 4, 2, 3) over the samples (NaN: an edge not measured on a sample,
    a row with q not finite is left out). Per edge, c_n is fitted on [1, q] by least squares over
    the samples where it is measured (joint directions that moved by less than ``q_resolution``
    RMS [rad] are left out of the fit); rho^2 = sum of squared residuals / (samples - parameters),
    less sigma_t^2 (4, 2) (the frame-to-frame part, counted apart in the floor), never below 0.
    Edges with fewer than ``min_dof`` residual degrees of freedom get 0.
    """
    q = np.asarray(q, dtype=float)
    n_c = np.asarray(n_c, dtype=float)
    rho2 = np.zeros((4, 2))
    rows = np.isfinite(q).all(axis=1)
    q, n_c = q[rows], n_c[rows]
    ok = np.isfinite(n_c).all(axis=-1)  # (n, 4, 2)
    cache: dict[bytes, tuple[np.ndarray, int]] = {}
    for i in range(4):
        for j in range(2):
            m = ok[:, i, j]
            n = int(m.sum())
            if n < min_dof + 1:
                continue
            key = m.tobytes()
            if key not in cache:
                qm = q[m]
                dq = qm - qm.mean(axis=0)
                u, s, _ = np.linalg.svd(dq, full_matrices=False)
                moved = u[:, s > q_resolution * math.sqrt(n)]  # the joint directions that moved (centred)
                basis = np.hstack((np.full((n, 1), 1.0 / math.sqrt(n)), moved))  # orthonormal: [1, q]
                cache[key] = (basis, basis.shape[1])
            basis, p = cache[key]
            if n - p < min_dof:
                continue
            y = n_c[m, i, j]
            y = y - y[0]  # exactly 0 for lines that did not change
            y = y - basis @ (basis.T @ y)
            rho2[i, j] = float((y * y).sum()) / (n - p)
    if sigma_t is not None:
        rho2 = rho2 - np.nan_to_num(np.asarray(sigma_t, dtype=float)) ** 2
    return np.sqrt(np.maximum(rho2, 0.0))
