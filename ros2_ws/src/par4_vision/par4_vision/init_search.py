"""Initial lock-on: find each leg's light band near its predicted axis (no clicks).

For a leg with predicted edges l^1, l^2 and axis ends a, b [px], sites C_m are spread along the
predicted axis (unit direction t, normal m = t rotated by +90 deg, signed position tau_m from the
middle). Along m, the predicted edges sit at s_m^+ and s_m^- (the edge whose outward normal is
+m and the one whose outward normal is -m). A candidate shift x moves both by x; its response at
site m is the weaker of the two edge contrasts (3-px differences, inside minus outside):

    r_m(x) = min( I(s^+ + x - 1.5) - I(s^+ + x + 1.5),  I(s^- + x + 1.5) - I(s^- + x - 1.5) ),

so a wide bright region (arm, nacelle) or a single edge scores low while a light band of the
leg's width scores high. A candidate line (shift c, slope k) scores the mean over the sites of
r_m(c + k tau_m); the best one within +-init_search_range px and +-init_angle_range_deg is kept,
weighted mildly towards the prediction so that the twin leg (0.1 m away, about 40-60 px in the
nominal images) is not taken for the leg. The predicted edges and ends are then moved by that
shift and rotation; the moving-edges passes refine them.
"""

from __future__ import annotations

import numpy as np

from .config import TrackerConfig
from .edges import foot, line_through
from .sampling import gather_profiles, in_bounds

__all__ = ["init_search"]

_STEP = 0.5  # [px] grid of the candidate shifts


def _interp_rows(prof: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Linear interpolation of each row of prof (N, K) at fractional indices idx (N, ...) -> (N, ...)."""
    n, k = prof.shape
    flat = idx.reshape(n, -1)
    i0 = np.clip(np.floor(flat).astype(np.int64), 0, k - 2)
    f = np.clip(flat - i0, 0.0, 1.0)
    v0 = np.take_along_axis(prof, i0, axis=1)
    v1 = np.take_along_axis(prof, i0 + 1, axis=1)
    return (v0 + f * (v1 - v0)).reshape(idx.shape)


def init_search(
    img: np.ndarray, p_lines: np.ndarray, p_ends: np.ndarray, cfg: TrackerConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lock onto L legs: p_lines (L, 2, 3) unit-2D-normal pixel lines, p_ends (L, 2, 2) -> (lines, ends, found).

    lines (L, 2, 3) and ends (L, 2, 2) are the prediction moved onto the best candidate; found (L,)
    is False when no candidate reaches ``cfg.min_contrast`` on enough sites (occluded, off-image,
    no contrast).
    """
    L = p_lines.shape[0]
    height, width = img.shape
    Mi = int(cfg.init_samples)
    a, b = p_ends[:, 0], p_ends[:, 1]
    ab = b - a
    length = np.linalg.norm(ab, axis=1)
    t_hat = ab / np.maximum(length, 1e-9)[:, None]
    m_hat = np.stack((-t_hat[:, 1], t_hat[:, 0]), axis=1)
    t = np.linspace(cfg.end_margin, 1.0 - cfg.end_margin, Mi)
    sites = a[:, None, :] + t[None, :, None] * ab[:, None, :]  # (L, Mi, 2)
    tau = (t[None, :] - 0.5) * length[:, None]  # (L, Mi)
    # Predicted edge positions along m from each site: s = -(l . (C, 1)) / (l_xy . m).
    dot_m = np.einsum("ljk,lk->lj", p_lines[..., :2], m_hat)  # (L, 2)
    dist = np.einsum("ljk,lmk->ljm", p_lines[..., :2], sites) + p_lines[..., 2:3]  # (L, 2, Mi)
    safe = np.where(np.abs(dot_m) > 1e-6, dot_m, 1e-6)
    s_edge = -dist / safe[..., None]
    plus_first = dot_m[:, 0] > 0.0
    s_plus = np.where(plus_first[:, None], s_edge[:, 0], s_edge[:, 1])
    s_minus = np.where(plus_first[:, None], s_edge[:, 1], s_edge[:, 0])
    D = float(cfg.init_search_range)
    k_max = np.tan(np.radians(cfg.init_angle_range_deg))
    slopes = np.linspace(-k_max, k_max, int(cfg.init_angle_steps)) if cfg.init_angle_steps > 1 else np.zeros(1)
    x_lim = D + k_max * 0.5 * float(np.max(length, initial=0.0)) + 1.0
    x_grid = np.arange(-x_lim, x_lim + 1e-9, _STEP)  # (X,)
    reach = float(np.max(np.abs(np.concatenate((s_plus, s_minus), axis=None)), initial=0.0)) + x_lim + 3.0
    reach = int(np.ceil(min(reach, 4.0 * D + 60.0)))
    offsets = np.arange(-reach, reach + 1, dtype=float)
    prof = gather_profiles(img, sites.reshape(-1, 2), np.repeat(m_hat, Mi, axis=0), offsets)  # (L*Mi, K)
    inside = in_bounds(sites + offsets[0] * m_hat[:, None], width, height, 0.0) & in_bounds(
        sites + offsets[-1] * m_hat[:, None], width, height, 0.0
    )
    # Fractional profile indices of the four probes, for every shift on the grid.
    sp = s_plus.reshape(-1, 1) + x_grid[None, :] - offsets[0]  # (L*Mi, X)
    sm = s_minus.reshape(-1, 1) + x_grid[None, :] - offsets[0]
    probes = np.stack((sp - 1.5, sp + 1.5, sm + 1.5, sm - 1.5), axis=1)  # (L*Mi, 4, X)
    v = _interp_rows(prof, probes)
    resp = np.minimum(v[:, 0] - v[:, 1], v[:, 2] - v[:, 3])  # (L*Mi, X)
    resp = np.maximum(resp, 0.0).reshape(L, Mi, -1)
    # Score of every (shift c, slope k): mean over the sites of resp at x = c + k tau.
    c_grid = np.arange(-D, D + 1e-9, _STEP)
    x = c_grid[None, :, None, None] + slopes[None, None, :, None] * tau[:, None, None, :]  # (L, C, A, Mi)
    xi = np.clip(np.rint((x - x_grid[0]) / _STEP).astype(np.int64), 0, x_grid.size - 1)
    r = np.take_along_axis(resp[:, None, None, :, :], xi[..., None], axis=-1)[..., 0]  # (L, C, A, Mi)
    w = inside[:, None, None, :].astype(float)
    n_in = inside.sum(axis=1)
    score = (r * w).sum(axis=-1) / np.maximum(n_in, 1)[:, None, None]  # (L, C, A)
    prior = 1.0 - 0.25 * (c_grid / D) ** 2
    flat = (score * prior[None, :, None]).reshape(L, -1)
    best = np.argmax(flat, axis=1)
    ci, ai = np.unravel_index(best, score.shape[1:])
    c = c_grid[ci]
    k = slopes[ai]
    best_score = score[np.arange(L), ci, ai]
    found = (best_score >= cfg.min_contrast) & (n_in >= max(3, Mi // 3))
    # Move the prediction: rotate by atan(k) about the axis middle, then shift by c along m.
    ang = np.arctan(k)
    cs, sn = np.cos(ang), np.sin(ang)
    R = np.stack((np.stack((cs, -sn), -1), np.stack((sn, cs), -1)), axis=1)  # (L, 2, 2) rotation by +ang
    # m = (-t_y, t_x) is t rotated by +90 deg, so R t = cos t + sin m: a site at tau moves by ~ k tau m.
    centre = 0.5 * (a + b)

    def move(p: np.ndarray) -> np.ndarray:
        return centre[:, None] + np.einsum("lij,lpj->lpi", R, p - centre[:, None]) + (c[:, None] * m_hat)[:, None]

    new_ends = move(p_ends)
    feet = np.stack([foot(np.broadcast_to(p_lines[:, j : j + 1], (L, 2, 3)), p_ends) for j in range(2)], axis=1)
    moved = np.stack([move(feet[:, j]) for j in range(2)], axis=1)  # (L, 2 edges, 2 pts, 2)
    ref = np.einsum("lij,lej->lei", R, p_lines[..., :2])
    new_lines = line_through(moved[:, :, 0], moved[:, :, 1], ref)
    return new_lines, new_ends, found
