"""Initial lock-on: find each leg's light band near its predicted axis (no clicks).

For a leg with predicted edges l^1, l^2 and axis ends a, b [px], sites C_m are spread along the
predicted axis (unit direction t, normal m = t rotated by +90 deg, signed position tau_m from the
middle). Along m, the predicted edges sit at s_m^+ and s_m^- (the edge whose outward normal is
+m and the one whose outward normal is -m). A candidate shift x moves both by x; its response at
site m is the weaker of the two edge contrasts (3-px differences, inside minus outside):

    r_m(x) = min( I(s^+ + x - 1.5) - I(s^+ + x + 1.5),  I(s^- + x + 1.5) - I(s^- + x - 1.5) ),

so a wide bright region (arm, nacelle) or a single edge scores low while a light band of the
leg's width scores high. A candidate line (shift c, slope k) scores the mean over the sites of
r_m(c + k tau_m).

The other bar of the parallelogram (leg i2, the "twin", H_i z_pi from the observed bar i1: the same
width and direction in the image, 40-60 px away in the nominal images) is as good a band as the leg
itself; where the model's prediction is off by half that distance (an uncalibrated model, a camera a
degree off), it is the nearer one. What tells them apart is the pair: the twin lies on a known side
of the observed bar, at an image offset the joints predict well (it depends on H_i and z_pi, and
hardly on the camera's pose or the arm's errors, which move both bars alike). Given the twin's
predicted edges, each candidate also scores the twin's band where the pair predicts it, at the same
shift, and the band one offset the other way (where a lock on the twin finds the observed bar),
each response taken as the best within +-``_TWIN_SLACK`` px (for the model's error on H_i and z_pi),
over the sites where the two bands do not overlap and the probes are in the image (and, for the
twin, within its extent):

    S = mean_m r_m(c + k tau_m),  S' and S'' the same of the twin's band and of the band beyond,
    score(c, k) = S + min(S', S) - min(S'', S),

so the observed bar (its twin there, nothing beyond) scores about 2 S, a lock on the twin (no twin
of its own, the observed bar beyond it) about 0, and a candidate earns the pair's credit only as far
as its own band is there. Without the twin (none given, or fewer than a third of the sites usable:
the bars overlap in the image, or are out of it) the score is S alone. The best candidate within
+-init_search_range px and +-init_angle_range_deg is kept, weighted mildly towards the prediction;
it is found when its own band (S) reaches ``min_contrast``. The predicted edges and ends are then
moved by that shift and rotation; the moving-edges passes refine them.
"""

from __future__ import annotations

import numpy as np

from par4_description.lines import cylinder_edge_normals

from .config import TrackerConfig
from .edges import foot, line_through
from .sampling import gather_profiles, in_bounds

__all__ = ["init_search", "twin_prediction"]

_STEP = 0.5  # [px] grid of the candidate shifts
_TWIN_SLACK = 4.0  # [px] error allowed on the twin's offset (measured up to 2.7 px in drawn worlds)
_TWIN_GAP = 3.0  # [px] least distance between the two bands for the twin's probes to count


def twin_prediction(ends_c: np.ndarray, radius: float, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The twin bars' image from their axis ends (A_i2, B_i2) ends_c (L, 2, 3) in F_c [m], radius R [m]
    and the camera matrix K -> (lines (L, 2, 3) unit-normal pixel lines, ends (L, 2, 2) [px]), the
    ``twin`` of :func:`init_search` (model.md "Edges of a leg": n^1, n^2 from n_vec = A x u; the labels
    do not matter here). NaN for a bar not in front of the camera or seen through its own axis."""
    ends_c = np.asarray(ends_c, dtype=float)
    A, B = ends_c[:, 0], ends_c[:, 1]
    d = B - A
    c, seen = cylinder_edge_normals(A, d / np.linalg.norm(d, axis=1, keepdims=True), np.full(len(A), float(radius)))
    ok = (A[:, 2] > 0.0) & (B[:, 2] > 0.0) & seen
    p = c @ np.linalg.inv(K)  # K^-T c per row
    p = p / np.linalg.norm(p[..., :2], axis=-1, keepdims=True)
    z = np.where(ok[:, None], ends_c[..., 2], 1.0)
    px = (ends_c @ np.asarray(K, dtype=float).T)[..., :2] / z[..., None]
    return np.where(ok[:, None, None], p, np.nan), np.where(ok[:, None, None], px, np.nan)


def _along(lines: np.ndarray, sites: np.ndarray, m_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where lines (L, 2, 3) cross the normals through the sites (L, Mi, 2) along m (L, 2): -> the
    positions s^+ and s^- (L, Mi) [px] of the edge whose normal is +m and of the one whose normal is -m."""
    dot_m = np.einsum("ljk,lk->lj", lines[..., :2], m_hat)  # (L, 2)
    dist = np.einsum("ljk,lmk->ljm", lines[..., :2], sites) + lines[..., 2:3]  # (L, 2, Mi)
    safe = np.where(np.abs(dot_m) > 1e-6, dot_m, 1e-6)
    s_edge = -dist / safe[..., None]
    plus_first = dot_m[:, 0] > 0.0
    return (np.where(plus_first[:, None], s_edge[:, 0], s_edge[:, 1]),
            np.where(plus_first[:, None], s_edge[:, 1], s_edge[:, 0]))


def _band_response(prof: np.ndarray, s_plus: np.ndarray, s_minus: np.ndarray, x_grid: np.ndarray,
                   origin: float) -> np.ndarray:
    """r_m(x) of the module docstring for every shift x of x_grid: prof (N, K) profiles starting at
    offset ``origin``, s_plus, s_minus (N,) -> (N, X), >= 0."""
    sp = s_plus.reshape(-1, 1) + x_grid[None, :] - origin  # (N, X) fractional profile indices
    sm = s_minus.reshape(-1, 1) + x_grid[None, :] - origin
    probes = np.stack((sp - 1.5, sp + 1.5, sm + 1.5, sm - 1.5), axis=1)  # (N, 4, X)
    v = _interp_rows(prof, probes)
    return np.maximum(np.minimum(v[:, 0] - v[:, 1], v[:, 2] - v[:, 3]), 0.0)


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
    img: np.ndarray, p_lines: np.ndarray, p_ends: np.ndarray, cfg: TrackerConfig,
    twin: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lock onto L legs: p_lines (L, 2, 3) unit-2D-normal pixel lines, p_ends (L, 2, 2) -> (lines, ends, found).

    twin: the predicted twin bars, (lines (L, 2, 3) unit-normal pixel lines, NaN for none; ends
    (L, 2, 2) [px], the projections of A_i2, B_i2), or None (module docstring).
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
    s_plus, s_minus = _along(p_lines, sites, m_hat)
    D = float(cfg.init_search_range)
    k_max = np.tan(np.radians(cfg.init_angle_range_deg))
    slopes = np.linspace(-k_max, k_max, int(cfg.init_angle_steps)) if cfg.init_angle_steps > 1 else np.zeros(1)
    x_lim = D + k_max * 0.5 * float(np.max(length, initial=0.0)) + 1.0
    x_grid = np.arange(-x_lim, x_lim + 1e-9, _STEP)  # (X,)
    reach = float(np.max(np.abs(np.concatenate((s_plus, s_minus), axis=None)), initial=0.0)) + x_lim + 3.0
    reach = int(np.ceil(min(reach, 4.0 * D + 60.0)))
    t_use, t_plus, t_minus, a_use, t_reach = _twin_sites(twin, sites, m_hat, s_plus, s_minus, x_lim, width, height,
                                                         cfg)
    full = max(reach, t_reach)
    offsets = np.arange(-full, full + 1, dtype=float)
    prof = gather_profiles(img, sites.reshape(-1, 2), np.repeat(m_hat, Mi, axis=0), offsets)  # (L*Mi, K)
    inside = in_bounds(sites - reach * m_hat[:, None], width, height, 0.0) & in_bounds(
        sites + reach * m_hat[:, None], width, height, 0.0
    )
    resp = _band_response(prof, s_plus.reshape(-1), s_minus.reshape(-1), x_grid, offsets[0]).reshape(L, Mi, -1)
    c_grid = np.arange(-D, D + 1e-9, _STEP)
    x = c_grid[None, :, None, None] + slopes[None, None, :, None] * tau[:, None, None, :]  # (L, C, A, Mi)
    xi = np.clip(np.rint((x - x_grid[0]) / _STEP).astype(np.int64), 0, x_grid.size - 1)

    def mean_at(r_sites: np.ndarray, use: np.ndarray) -> np.ndarray:
        """Score of every (shift c, slope k): mean over the sites ``use`` of r_sites at x = c + k tau."""
        r = np.take_along_axis(r_sites[:, None, None, :, :], xi[..., None], axis=-1)[..., 0]  # (L, C, A, Mi)
        return (r * use[:, None, None, :]).sum(axis=-1) / np.maximum(use.sum(axis=1), 1)[:, None, None]

    score = mean_at(resp, inside.astype(float))  # (L, C, A)
    n_in = inside.sum(axis=1)
    total = score
    if t_use is not None:
        slack = int(round(_TWIN_SLACK / _STEP))  # best within +-slack grid steps

        def other_bar(plus: np.ndarray, minus: np.ndarray, use: np.ndarray) -> np.ndarray:
            """min(S_other, S): the band at (plus, minus) (L, Mi), over the sites ``use``, 0 for a leg
            with too few of them."""
            r = _band_response(prof, plus.reshape(-1), minus.reshape(-1), x_grid, offsets[0])
            padded = np.pad(r, ((0, 0), (slack, slack)), mode="edge")
            r = np.max(np.stack([padded[:, j : j + x_grid.size] for j in range(2 * slack + 1)]), axis=0)
            counted = use.sum(axis=1) >= max(3, Mi // 3)
            return np.where(counted[:, None, None], np.minimum(mean_at(r.reshape(L, Mi, -1), use.astype(float)),
                                                               score), 0.0)

        shift = 0.5 * (t_plus + t_minus) - 0.5 * (s_plus + s_minus)  # the twin's offset along m at each site
        total = score + other_bar(t_plus, t_minus, t_use) - other_bar(t_plus - 2 * shift, t_minus - 2 * shift, a_use)
    prior = 1.0 - 0.25 * (c_grid / D) ** 2
    flat = (total * prior[None, :, None]).reshape(L, -1)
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


def _twin_sites(twin, sites, m_hat, s_plus, s_minus, x_lim, width, height, cfg):
    """Where the twin's band is probed: -> (use (L, Mi) bool or None, t_plus, t_minus (L, Mi) [px] along
    m, the profile reach it needs [px]). A site counts when the twin's edges cross its normal within
    the twin's extent (its axis ends, ``end_margin`` in from each), the two bands are at least
    ``_TWIN_GAP`` px apart there, and every probe of every shift is inside the image."""
    if twin is None:
        return None, None, None, None, 0
    t_lines, t_ends = (np.asarray(v, dtype=float) for v in twin)
    finite = np.isfinite(t_lines).all(axis=(1, 2)) & np.isfinite(t_ends).all(axis=(1, 2))
    if not finite.any():
        return None, None, None, None, 0
    t_lines = np.where(finite[:, None, None], t_lines, np.array([1.0, 0.0, 0.0]))
    t_ends = np.where(finite[:, None, None], t_ends, 0.0)
    t_plus, t_minus = _along(t_lines, sites, m_hat)
    lo, hi = np.minimum(t_plus, t_minus), np.maximum(t_plus, t_minus)
    apart = (lo >= np.maximum(s_plus, s_minus) + _TWIN_GAP) | (hi <= np.minimum(s_plus, s_minus) - _TWIN_GAP)
    mid = sites + (0.5 * (lo + hi))[..., None] * m_hat[:, None]  # the twin's axis at each site
    ta, tb = t_ends[:, 0], t_ends[:, 1]
    tab = tb - ta
    frac = np.einsum("lmk,lk->lm", mid - ta[:, None], tab) / np.maximum((tab * tab).sum(axis=1), 1e-9)[:, None]
    within = (frac >= cfg.end_margin) & (frac <= 1.0 - cfg.end_margin)
    near = np.ceil(lo - x_lim - 3.0 - _TWIN_SLACK)
    far = np.ceil(hi + x_lim + 3.0 + _TWIN_SLACK)
    limit = 4.0 * cfg.init_search_range + 120.0  # the twin is 40-60 px off in the nominal images
    shift = 0.5 * (lo + hi) - 0.5 * (s_plus + s_minus)
    a_near, a_far = near - 2.0 * shift, far - 2.0 * shift  # the band one offset the other way
    base = finite[:, None] & apart & within & np.isfinite(lo) & np.isfinite(hi)

    def probed(n: np.ndarray, f: np.ndarray) -> np.ndarray:
        ok = base & (np.abs(n) <= limit) & (np.abs(f) <= limit)
        ok &= in_bounds(sites + np.where(ok, n, 0.0)[..., None] * m_hat[:, None], width, height, 0.0)
        return ok & in_bounds(sites + np.where(ok, f, 0.0)[..., None] * m_hat[:, None], width, height, 0.0)

    use, a_use = probed(near, far), probed(a_near, a_far)
    if not (use.any() or a_use.any()):
        return None, None, None, None, 0
    reach = int(np.max(np.concatenate((np.maximum(np.abs(near), np.abs(far))[use],
                                       np.maximum(np.abs(a_near), np.abs(a_far))[a_use]))))
    keep = use | a_use
    return use, np.where(keep, t_plus, 0.0), np.where(keep, t_minus, 0.0), a_use, reach
