"""How much of ||e|| the image noise explains: the spread of each measured edge normal (no ROS).

Noise model (stated once). The vision fits each edge as a line through n sample points spread
evenly over a fraction ``span`` of the leg's image (between the projections of A_i1 and
B_i1 = A_i1 + L u_i, seed eqs. 5-6), each point off the true line by an independent error of
standard deviation sigma. The fit's RMS residual r estimates sigma^2 = n r^2 / (n - 2) (two line
parameters). For a least-squares line through points with spread S^2 = sum (s_k - s_bar)^2 =
n l^2 / 12 along it (l = span x image length [px]), the angle phi and the offset d at the
samples' centre m are uncorrelated, with

    var(phi) = sigma^2 / S^2 = 12 r^2 / ((n - 2) l^2),      var(d) = sigma^2 / n = r^2 / (n - 2).

The pixel line p = (cos phi, sin phi, -(cos phi, sin phi) . m) moves by dp/dphi = (t, -t . m)
(t = (-sin phi, cos phi): a rotation about m) and dp/dd = (0, 0, -1); the camera normal
c_n = K^T p / |K^T p| (seed eq. 2) by dc_n = (I - c_n c_n^T) K^T dp / |K^T p|, so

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
"""

from __future__ import annotations

import math

import numpy as np

from par4_description.params import Par4Params

from .features import leg_geometry

__all__ = ["edge_normal_sigma", "expected_error_floor"]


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
    cam = params.camera
    K = cam.K
    L = params.robot.forearm_length
    ends = np.stack((geom.A_c, geom.A_c + L * geom.u_c), axis=1)  # (4, 2 ends, 3) in F_c
    if not (ends[..., 2] > 0.0).all():
        return None
    pix = ends @ K.T
    pix = pix[..., :2] / pix[..., 2:3]  # (4, 2, 2) [px]
    length = span * np.linalg.norm(pix[:, 1] - pix[:, 0], axis=1)  # (4,)
    centre = pix.mean(axis=1)  # (4, 2)
    out = np.zeros((4, 2))
    for i in range(4):
        for j in range(2):
            n = int(num_samples[i, j])
            r = float(residual[i, j])
            if not valid[i, j] or n < 3 or not math.isfinite(r) or length[i] <= 0.0:
                continue
            p = np.asarray(n_p[i, j], dtype=float)
            p = p / math.hypot(p[0], p[1])
            t = np.array([-p[1], p[0]])
            dp_phi = np.array([t[0], t[1], -float(t @ centre[i])])
            dp_d = np.array([0.0, 0.0, -1.0])
            kp = K.T @ p
            c = kp / np.linalg.norm(kp)
            proj = (np.eye(3) - np.outer(c, c)) @ K.T / np.linalg.norm(kp)
            var_phi = 12.0 * r * r / ((n - 2) * length[i] ** 2)
            var_d = r * r / (n - 2)
            out[i, j] = math.sqrt(var_phi * float(np.sum((proj @ dp_phi) ** 2))
                                  + var_d * float(np.sum((proj @ dp_d) ** 2)))
    return out


def expected_error_floor(sigma_t: np.ndarray, sigma: np.ndarray, used: np.ndarray, goal_measured: bool,
                         bias_share: float) -> float:
    """The ||e_c|| the image explains near the goal (module docstring): sigma_t (4, 2) random part,
    sigma (4, 2) fit spread (:func:`edge_normal_sigma`), used (4, 2)."""
    share = bias_share if goal_measured else 1.0
    var = np.where(used, sigma_t * sigma_t + (share * sigma) ** 2, 0.0)
    return math.sqrt(float(np.nansum(var)) * (2.0 if goal_measured else 1.0))
