"""Line refinement by coverage integration along fixed pixel rows or columns (numba kernel).

After the moving-edges passes, each edge's line is refined from the image alone, with no per-site
discrete choice, so that the refined line is a continuous function of the image and of the line
it starts from:

- An edge closer to vertical is read along image rows, one closer to horizontal along columns.
  In every row (column) the line crosses between the ends of its sampled segment, a window of
  half-width ``half_window`` px *along the edge normal* (``half_window / a`` px along the row,
  a = |normal component along the row|) is centred on the line's crossing, its two end pixels
  weighted by the fraction of them inside (the window slides continuously with the line).
- The two side levels are fitted per edge from the window pixels farther than ``band`` px from the
  line: outside a level linear along the edge, inside the same plus a term linear in the distance
  to the line (the shading of a cylinder towards its silhouette), by weighted least squares over
  the same pixels and weights as the sums below (so the fit residuals of those pixels cancel in
  the sums).
- Each pixel's coverage c_k = (I_k - I_out) / (I_in(d_k) - I_out); summed over the window with its
  weights, it is the length of the window inside the leg: the crossing, exactly for a box-filtered
  straight edge, and unchanged by a symmetric blur that stays inside the window (the sum of a
  convolved step is the sum of the step).
- A weighted least-squares line through the crossings (abscissa against row), weights tapering
  linearly to zero over ``taper`` (fraction of the segment) at each end, times a flatness weight
  per row: the window's outermost pixel on each side must lie within ``flat_tolerance`` grey
  levels of its fitted level (weight 1), falling linearly to 0 at twice that (another structure
  -- an arm, the twin leg, the nacelle -- inside the window).
- ``iterations`` times, each window centred on the previous refined line.

An edge keeps its input line (flag False) when too few rows carry weight (``min_rows``) or the
contrast between the levels is below ``min_contrast``; a refined line that moved more than
``max_shift`` px from the input over the segment is blended back towards it, to the input line at
twice that shift (a refinement that far has likely followed another structure).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["RefineSettings", "DEFAULT_REFINE", "refine_lines"]

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


class RefineSettings(NamedTuple):
    """Settings of :func:`refine_lines` (see the module docstring); build with these exact types."""

    inner_window: float  # the window reaches this far inside the leg [px along the normal]
    outer_window: float  # and this far outside it [px]
    band: float  # outside: the level from the window pixels at least this far out [px]
    inner_band: float  # inside: the level from the pixels between inner_band ...
    inner_reach: float  # ... and inner_reach inside [px]
    level_rows: int  # levels smoothed along the edge over +-level_rows rows (triangular weights)
    taper: float  # [fraction of the segment] weight ramp at each end
    flat_tolerance: float  # [grey levels] window end off its level: weight 1 below, 0 at twice this
    iterations: int
    min_rows: float  # sum of row weights needed
    min_contrast: float  # [grey levels]
    max_shift: float  # [px] refined line kept up to this shift from the input, the input's from twice it
    robust_floor: float  # [px] Tukey cut-off of the crossings' residuals: at least this ...
    robust_cap: float  # [px] ... at most this (4.685 x 1.4826 x median |residual| between)


DEFAULT_REFINE = RefineSettings(
    inner_window=1.0,
    outer_window=3.0,
    band=1.5,
    inner_band=0.5,
    inner_reach=1.0,
    level_rows=4,
    taper=0.15,
    flat_tolerance=12.0,
    iterations=4,
    min_rows=8.0,
    min_contrast=20.0,
    max_shift=0.05,
    robust_floor=0.3,
    robust_cap=1.0,
)


@njit(**_JIT)
def _refine_one(flat, width, height, line, seg, s):
    """One edge: -> refined unit line (3,), ok, rows weight, RMS crossing residual [px]."""
    n0, n1, c0 = line[0], line[1], line[2]
    nn = math.sqrt(n0 * n0 + n1 * n1)
    out = np.empty(3)
    out[0], out[1], out[2] = line[0], line[1], line[2]
    if not nn > 0.0:
        return out, False, 0.0, 0.0
    n0, n1, c0 = n0 / nn, n1 / nn, c0 / nn
    horiz = abs(n0) >= abs(n1)  # rows: the edge is closer to vertical
    na = n0 if horiz else n1
    no = n1 if horiz else n0
    a = abs(na)
    sgn = 1.0 if na >= 0.0 else -1.0
    lim_a = (width if horiz else height) - 1.0
    lim_o = (height if horiz else width) - 1.0
    stride_a = 1 if horiz else width
    stride_o = width if horiz else 1
    o_a = seg[0, 1] if horiz else seg[0, 0]
    o_b = seg[1, 1] if horiz else seg[1, 0]
    o_lo, o_hi = min(o_a, o_b), max(o_a, o_b)
    span = o_hi - o_lo
    r0 = int(math.ceil(max(o_lo, 0.0)))
    r1 = int(math.floor(min(o_hi, lim_o)))
    if r1 - r0 < 3 or not span > 0.0:
        return out, False, 0.0, 0.0
    H_in = s.inner_window / a
    H_out = s.outer_window / a
    reach = max(s.inner_reach, s.inner_window) / a
    u_lo = max(reach, H_in) + 0.5  # pixels with -u_lo < u < u_hi carry weight (u: along the row, outwards)
    u_hi = H_out + 0.5
    P = int(u_lo + u_hi) + 3
    band_u = s.band / a
    inner_u = s.inner_band / a
    last_u = (s.outer_window - 1.0) / a
    R = r1 - r0 + 1
    L = s.level_rows
    wt = np.zeros(R)  # taper (and inside the image)
    wprev = np.ones(R)  # robust x flatness weight of the previous iteration (the level fits use it)
    wrow = np.zeros(R)
    so_w = np.zeros(R)
    so_v = np.zeros(R)
    si_w = np.zeros(R)
    si_v = np.zeros(R)
    res = np.zeros(R)
    buf = np.zeros(R)
    xs = np.zeros(R)
    xst = np.zeros(R)
    U = np.zeros((R, P))  # the row's pixels: u and grey level
    V = np.zeros((R, P))
    npx = np.zeros(R, dtype=np.int64)
    la, lo_, lc = na, no, c0  # current line in (along, other) coordinates: la x + lo y + lc = 0
    weight_sum = 0.0
    rms = 0.0
    for _it in range(s.iterations):
        # 1. each row's pixels and level sums, outside and inside
        for r in range(R):
            o = float(r0 + r)
            t = (o - o_lo) / span
            w_t = min(min(t, 1.0 - t) / s.taper, 1.0) if s.taper > 0.0 else 1.0
            xstar = -(lo_ * o + lc) / la
            xst[r] = xstar
            if sgn > 0.0:
                k0 = int(math.ceil(xstar - u_lo))
                k1 = int(math.floor(xstar + u_hi))
            else:
                k0 = int(math.ceil(xstar - u_hi))
                k1 = int(math.floor(xstar + u_lo))
            so_w[r] = so_v[r] = si_w[r] = si_v[r] = 0.0
            npx[r] = 0
            if not w_t > 0.0 or k0 < 0 or k1 > lim_a or k1 - k0 + 1 > P:
                wt[r] = 0.0
                continue
            wt[r] = w_t
            base = int(o) * stride_o
            m = 0
            for k in range(k0, k1 + 1):
                u = sgn * (k - xstar)
                v = float(flat[base + k * stride_a])
                U[r, m] = u
                V[r, m] = v
                m += 1
                if u >= band_u:
                    om = min(u_hi - u, 1.0)
                    if om > 0.0:
                        so_w[r] += om
                        so_v[r] += om * v
                elif u <= -inner_u:
                    om = min(u + reach + 0.5, 1.0)
                    if om > 0.0:
                        si_w[r] += om
                        si_v[r] += om * v
            npx[r] = m
        # 2. per row: levels smoothed along the edge, coverage sum, flatness, crossing
        for r in range(R):
            wrow[r] = 0.0
            if not wt[r] > 0.0:
                continue
            aw = av = bw = bv = 0.0
            for j in range(max(r - L, 0), min(r + L, R - 1) + 1):
                kappa = (L + 1 - abs(j - r)) * wprev[j] * wt[j]
                aw += kappa * so_w[j]
                av += kappa * so_v[j]
                bw += kappa * si_w[j]
                bv += kappa * si_v[j]
            if not (aw > 0.0 and bw > 0.0):
                continue
            i_out = av / aw
            i_in = bv / bw
            span_i = i_in - i_out
            if not span_i >= s.min_contrast:
                continue
            S = 0.0
            e_out = w_out = e_in = w_in = 0.0
            for m in range(npx[r]):
                u = U[r, m]
                v = V[r, m]
                om = min(max(u_hi - u, 0.0), 1.0) * min(max(u + H_in + 0.5, 0.0), 1.0)
                S += om * (v - i_out)
                # flatness: the window's last pixel outside, the level pixels inside
                if u >= last_u:
                    om = min(max(u_hi - u, 0.0), 1.0)
                    e_out += om * (v - i_out)
                    w_out += om
                elif u <= -inner_u:
                    om = min(max(u + reach + 0.5, 0.0), 1.0)
                    e_in += om * (v - i_in)
                    w_in += om
            S /= span_i
            dev = 0.0
            if w_out > 0.0:
                dev = max(dev, abs(e_out / w_out))
            if w_in > 0.0:
                dev = max(dev, abs(e_in / w_in))
            tol = s.flat_tolerance
            wrow[r] = wt[r] * min(max((2.0 * tol - dev) / tol, 0.0), 1.0)
            u_e = S - H_in  # along the row from the current line, positive outwards
            xs[r] = xst[r] + sgn * u_e
            res[r] = a * u_e
        # 3. robust weights about the current line (Tukey)
        nb = 0
        for r in range(R):
            if wrow[r] > 0.0:
                buf[nb] = abs(res[r])
                nb += 1
        if nb < 4:
            return out, False, 0.0, 0.0
        cut = min(max(s.robust_floor, 4.685 * 1.4826 * np.median(buf[:nb])), s.robust_cap)
        for r in range(R):
            if wrow[r] > 0.0:
                z = res[r] / cut
                wr = (1.0 - z * z) ** 2 if abs(z) < 1.0 else 0.0
                wprev[r] = wr * wrow[r] / wt[r]
                wrow[r] *= wr
            else:
                wprev[r] = 0.0
        # 4. weighted LS through the crossings: x = alpha + beta (o - o_mid)
        o_mid = 0.5 * (r0 + r1)
        sw = swo = swoo = swx = swox = 0.0
        for r in range(R):
            w = wrow[r]
            if w > 0.0:
                oo = float(r0 + r) - o_mid
                sw += w
                swo += w * oo
                swoo += w * oo * oo
                swx += w * xs[r]
                swox += w * oo * xs[r]
        det = sw * swoo - swo * swo
        if sw < s.min_rows or not det > 0.0:
            return out, False, sw, 0.0
        alpha = (swx * swoo - swo * swox) / det
        beta = (sw * swox - swo * swx) / det
        # x - alpha - beta (o - o_mid) = 0, oriented as the input (sign of the along component)
        m = math.sqrt(1.0 + beta * beta)
        la = sgn / m
        lo_ = -sgn * beta / m
        lc = -sgn * (alpha - beta * o_mid) / m
        ss = 0.0
        for r in range(R):
            if wrow[r] > 0.0:
                e = xs[r] - alpha - beta * (float(r0 + r) - o_mid)
                ss += wrow[r] * e * e
        rms = math.sqrt(ss / sw) * a
        weight_sum = sw
    if horiz:
        out[0], out[1], out[2] = la, lo_, lc
    else:
        out[0], out[1], out[2] = lo_, la, lc
    # A refinement that moved the line far over the segment has likely followed another structure:
    # full up to max_shift, blended back to the input line by twice that (continuously).
    shift = 0.0
    for j in range(2):
        d_old = n0 * seg[j, 0] + n1 * seg[j, 1] + c0
        d_new = out[0] * seg[j, 0] + out[1] * seg[j, 1] + out[2]
        shift = max(shift, abs(d_new - d_old))
    lam = min(max((2.0 * s.max_shift - shift) / s.max_shift, 0.0), 1.0)
    if not lam > 0.0:
        out[0], out[1], out[2] = n0, n1, c0
        return out, False, weight_sum, rms
    b0 = lam * out[0] + (1.0 - lam) * n0
    b1 = lam * out[1] + (1.0 - lam) * n1
    b2 = lam * out[2] + (1.0 - lam) * c0
    m = math.sqrt(b0 * b0 + b1 * b1)
    out[0], out[1], out[2] = b0 / m, b1 / m, b2 / m
    return out, True, weight_sum, rms


@njit(**_JIT)
def refine_lines(flat, width, height, lines, segments, todo, settings):
    """Refine E edges (see the module docstring): flat image (H W,), lines (E, 3) with unit normals,
    segments (E, 2, 2) [px], todo (E,) bool -> lines (E, 3) (input lines where not refined),
    refined (E,) bool, row weight (E,), RMS of the crossings about the refined line (E,) [px]."""
    E = lines.shape[0]
    out = lines.copy()
    refined = np.zeros(E, dtype=np.bool_)
    weight = np.zeros(E)
    rms = np.zeros(E)
    for e in range(E):
        if not todo[e]:
            continue
        ln, ok, w, r = _refine_one(flat, width, height, lines[e], segments[e], settings)
        if ok:
            for i in range(3):
                out[e, i] = ln[i]
        refined[e] = ok
        weight[e] = w
        rms[e] = r
    return out, refined, weight, rms
