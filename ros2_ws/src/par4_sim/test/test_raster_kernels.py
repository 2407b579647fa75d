"""The compiled rasteriser (``par4_sim.raster_kernels``) against an independent numpy rasteriser.

The reference below rasterises the same primitives another way (vectorised numpy, boxes composited
in layers, flat solids filled by OpenCV); it is the test's oracle only. Images must be equal
pixel for pixel, with every option (noise, blur, illumination, distractor), for several cameras.
"""

import math

import cv2
import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import random_poses
from par4_description.params import rpy_to_matrix
from par4_sim.render import Renderer, RenderOptions
from par4_sim.scene import Appearance

PARAMS = load_params()
_FILL_INSET, _FILL_SAFE, _FILL_SHIFT = 1.5, 2.5, 8


def _row_intervals(a, e, tau_in, width):
    inv = 1.0 / a
    b = np.empty((2, *a.shape))
    np.multiply(0.5 - e, inv, out=b[0])
    np.multiply(tau_in - 0.5, inv, out=b[1])
    b[1] += b[0]
    neg = a < 0.0
    lo = np.where(neg, b, -np.inf).max(axis=1)
    hi = np.where(neg, np.inf, b).min(axis=1)
    lo = np.ceil(np.minimum(np.maximum(lo, -2.0), width + 2.0)).astype(np.int64)
    hi = np.floor(np.minimum(np.maximum(hi, -3.0), width + 1.0)).astype(np.int64)
    return lo[0], hi[0], lo[1], hi[1]


def _inset_polygon(sides, inset):
    s = [(a, b, c + inset) for a, b, c in sides.tolist()]
    pts = []
    for k in range(len(s)):
        (ap, bp, cp), (a, b, c) = s[k - 1], s[k]
        w = ap * b - bp * a
        if abs(w) < 1e-12:
            return None
        pts.append(((bp * c - cp * b) / w, (cp * a - ap * c) / w))
    for u, v in pts:
        if any(a * u + b * v + c > 1e-6 for a, b, c in s):
            return None
    return np.array(pts)


def _layers(vmin, vmax):
    over = (
        (vmin[:, None, 0] <= vmax[None, :, 0])
        & (vmin[None, :, 0] <= vmax[:, None, 0])
        & (vmin[:, None, 1] <= vmax[None, :, 1])
        & (vmin[None, :, 1] <= vmax[:, None, 1])
    )
    rows, cols = np.nonzero(np.tril(over, -1))
    layer = [0] * len(vmin)
    for p, q in zip(rows.tolist(), cols.tolist(), strict=True):
        if layer[q] >= layer[p]:
            layer[p] = layer[q] + 1
    return np.array(layer, dtype=np.int64)


def _expand(starts, counts):
    total = int(counts.sum())
    if total == 0:
        return np.empty(0, dtype=np.int64)
    first = np.cumsum(counts) - counts
    return np.arange(total, dtype=np.int64) + np.repeat(starts - first, counts)


def _shade(d0, d1, edge, amp, rim):
    r = np.maximum(d0, d1)
    r *= -1.0
    half = d0 + d1
    half *= -0.5
    half -= rim
    np.maximum(half, 1e-3, out=half)
    r -= rim
    r /= half
    np.clip(r, 0.0, 1.0, out=r)
    out = 2.0 - r
    out *= r
    out *= amp
    out += edge
    return out


def reference_rasterise(renderer: Renderer, prims, order):
    """``Renderer._rasterise`` in numpy: the test's oracle for the compiled kernel."""
    W, H = renderer.width, renderer.height
    rim = renderer.appearance.rim
    nverts_all = (prims["lines"][..., 2] != -1e9).sum(axis=1)  # padding sides are (1e-12, 0, -1e9)
    verts = prims["verts"][order]
    vmin, vmax = verts.min(axis=1), verts.max(axis=1)
    lay = _layers(vmin - 1.5, vmax + 1.5)
    perm = np.argsort(lay, kind="stable")
    order, layer = order[perm], lay[perm]
    verts, vmin, vmax = verts[perm], vmin[perm], vmax[perm]
    lines = prims["lines"][order]
    edge, amp = prims["edge"][order], prims["amp"][order]
    fills = {}
    for p in np.flatnonzero(amp == 0.0):
        inset = _inset_polygon(lines[p, : nverts_all[order[p]]], _FILL_INSET)
        if inset is not None:
            fills[int(p)] = np.rint(inset * float(1 << _FILL_SHIFT)).astype(np.int32)
    filled = np.zeros(len(order), dtype=bool)
    filled[list(fills)] = True
    r0 = np.minimum(np.maximum(np.floor(vmin[:, 1]) - 3, 0), H).astype(np.int64)
    r1 = np.minimum(np.maximum(np.ceil(vmax[:, 1]) + 3, -1), H - 1).astype(np.int64)
    cols_in = (vmax[:, 0] >= -3) & (vmin[:, 0] <= W + 2)
    nrows = np.where(cols_in, np.maximum(r1 - r0 + 1, 0), 0)
    v = _expand(r0, nrows)
    LT = np.repeat(lines.transpose(2, 1, 0), nrows, axis=2)
    a = LT[0]
    e = LT[1] * v + LT[2]
    filled_r = np.repeat(filled, nrows)
    lo, hi, ilo, ihi = _row_intervals(a, e, np.where(filled_r, -_FILL_SAFE, -0.5), W)
    lo_c, hi_c = np.maximum(lo, 0), np.minimum(hi, W - 1)
    inner = ilo <= ihi
    left_end = np.where(inner, np.minimum(ilo - 1, hi_c), hi_c)
    right_start = np.where(inner, np.maximum(ihi + 1, lo_c), W)
    nl = np.maximum(left_end - lo_c + 1, 0)
    nrt = np.maximum(hi_c - right_start + 1, 0)
    i_lo = np.maximum(ilo, 0)
    ni = np.where(inner & ~filled_r, np.maximum(np.minimum(ihi, W - 1) - i_lo + 1, 0), 0)
    K = a.shape[0]
    rows = np.empty((2 * K + 3, len(v)))
    rows[:K], rows[K : 2 * K] = a, e
    rows[2 * K], rows[2 * K + 1] = np.repeat(edge, nrows), np.repeat(amp, nrows)
    np.multiply(v, W, out=rows[2 * K + 2])
    nb = nl + nrt
    runs = np.empty((2, len(v), 2), dtype=np.int64)
    runs[0, :, 0], runs[0, :, 1], runs[1, :, 0], runs[1, :, 1] = lo_c, right_start, nl, nrt
    ub = _expand(runs[0].reshape(-1), runs[1].reshape(-1))
    rb = np.repeat(rows, nb, axis=1)
    d = rb[:K] * ub + rb[K : 2 * K]
    cov = np.subtract(0.5, d.max(axis=0))
    np.maximum(cov, 0.0, out=cov)
    np.minimum(cov, 1.0, out=cov)
    cov = cov.astype(np.float32)
    grey_b = _shade(d[0], d[1], rb[2 * K], rb[2 * K + 1], rim).astype(np.float32)
    idx_b = rb[2 * K + 2].astype(np.int64) + ub
    ui = _expand(i_lo, ni)
    ri = np.repeat(rows[[0, 1, K, K + 1, 2 * K, 2 * K + 1]].astype(np.float32), ni, axis=1)
    uf = ui.astype(np.float32)
    grey_i = _shade(ri[0] * uf + ri[2], ri[1] * uf + ri[3], ri[4], ri[5], rim)
    grey_i += 0.5
    grey_i = grey_i.astype(np.uint8)
    idx_i = np.repeat(v * W, ni) + ui
    n_layers = int(layer[-1]) + 1 if len(layer) else 0
    first = np.concatenate(([0], np.cumsum(np.bincount(layer, minlength=n_layers))))
    first_row = np.concatenate(([0], np.cumsum(nrows)))[first]
    cb = np.concatenate(([0], np.cumsum(nb)))[first_row]
    ci = np.concatenate(([0], np.cumsum(ni)))[first_row]
    img = renderer._background_u8.copy()
    flat = img.reshape(-1)
    for k in range(n_layers):
        for p in range(first[k], first[k + 1]):
            if p in fills:
                cv2.fillConvexPoly(img, fills[p], int(round(edge[p])), cv2.LINE_8, _FILL_SHIFT)
        if ci[k + 1] > ci[k]:
            flat[idx_i[ci[k] : ci[k + 1]]] = grey_i[ci[k] : ci[k + 1]]
        if cb[k + 1] > cb[k]:
            sl = slice(cb[k], cb[k + 1])
            ib = idx_b[sl]
            under = flat[ib].astype(np.float32)
            under += cov[sl] * (grey_b[sl] - under) + 0.5
            flat[ib] = under.astype(np.uint8)
    return img


def _reference_renderer(params, options, appearance=None) -> Renderer:
    r = Renderer(params, options, appearance)
    r._rasterise = lambda prims, order: reference_rasterise(r, prims, order)
    return r


def _tilted():
    z_c = rpy_to_matrix(np.radians([12.0, -8.0, 25.0]))[:, 2]
    position = np.array([0.0, 0.0, -0.55]) - 2.6 * z_c
    return load_params(overrides={"camera.rpy_deg": [12.0, -8.0, 25.0], "camera.position": position.tolist()})


CAMERAS = {
    "nominal": lambda: PARAMS,
    "tilted": _tilted,
    "zoomed (legs leave the image)": lambda: load_params(overrides={"camera.fx": 2600.0, "camera.fy": 2600.0}),
}
OPTIONS = {
    "clean": {},
    "distractor": {"distractor": True},
    "noise + blur": {"noise_sigma": 3.0, "blur_sigma": 1.0, "seed": 5},
    "illumination": {"gain": 1.2, "offset": -15.0, "flicker_amplitude": 0.2, "noise_sigma": 2.0, "seed": 9},
}


@pytest.mark.parametrize("camera", list(CAMERAS))
@pytest.mark.parametrize("option", list(OPTIONS))
def test_images_equal_the_numpy_rasteriser(camera, option):
    params = CAMERAS[camera]()
    new = Renderer(params, RenderOptions(**OPTIONS[option]))
    ref = _reference_renderer(params, RenderOptions(**OPTIONS[option]))
    named = [np.asarray(x, dtype=float) for x in [params.start_pose, *params.scenarios.values()]]
    for k, X in enumerate(named + list(random_poses(params, 8, np.random.default_rng(21)))):
        q, t = igm(params.robot, X), 0.43 * k
        a, b = new.render(q, X, t), ref.render(q, X, t)
        assert np.array_equal(a.image, b.image), f"{np.count_nonzero(a.image != b.image)} pixels differ at X = {X}"
        assert np.array_equal(a.edges_pixel, b.edges_pixel) and np.array_equal(a.visible_fraction, b.visible_fraction)


def test_non_integer_grey_levels_and_a_wider_rim():
    look = Appearance(leg_edge=177.3, leg_amp=41.7, arm_edge=111.6, plate_c4=127.8, plate_c1=138.2, distractor=199.6,
                      rim=1.7)  # fmt: skip
    opts = RenderOptions(distractor=True)
    new, ref = Renderer(PARAMS, opts, look), _reference_renderer(PARAMS, opts, look)
    for k, X in enumerate(random_poses(PARAMS, 6, np.random.default_rng(4))):
        q = igm(PARAMS.robot, X)
        assert np.array_equal(new.render(q, X, 0.7 * k).image, ref.render(q, X, 0.7 * k).image)


def test_the_reference_is_not_trivially_equal():
    """Guard: the oracle draws the robot (an empty or background-only image would compare equal too)."""
    r = _reference_renderer(PARAMS, RenderOptions())
    X = PARAMS.start_pose
    img = r.render(igm(PARAMS.robot, X), X).image
    assert np.count_nonzero(img != r._background_u8) > 5000 and math.isclose(float(img.max()), 218.0, abs_tol=3.0)
