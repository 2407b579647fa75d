"""The coverage refinement of the lines (par4_vision.refine): on synthetic box-filtered edges, where it
is exact, under a symmetric blur, and inside the tracker on renders (``TrackerConfig.refine``)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from par4_vision.config import TrackerConfig
from par4_vision.edges import segment_line_error
from par4_vision.prediction import predict_from_joints
from par4_vision.refine import DEFAULT_REFINE, refine_lines
from par4_vision.tracker import Tracker

W, H = 160, 160
# A symmetric window (as far inside as outside): both ends on flat sides in the synthetic images;
# no blending back to the start (the starts here are off on purpose).
SYMMETRIC = DEFAULT_REFINE._replace(inner_window=3.0, inner_reach=3.0, outer_window=3.0, band=1.5, inner_band=1.5,
                                    max_shift=1.0)


def _edge_image(angle_deg: float, offset: float, blur: float = 0.0, i_out: float = 50.0, i_in: float = 180.0):
    """(H, W) float32 image of the half-plane n.p + c < 0 (inside, grey i_in) by its pixel area
    coverage (per pixel the exact inside length along the axis nearer the normal, integrated over
    256 strips across), optionally Gaussian-blurred; -> image, unit line (3,)."""
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a)])
    c = -(n @ np.array([W / 2.0, H / 2.0])) - offset
    v, u = np.mgrid[0:H, 0:W].astype(float)
    swap = abs(n[0]) < abs(n[1])  # integrate along v (exactly) over strips in u
    na, no = (n[1], n[0]) if swap else (n[0], n[1])
    pa, po = (v, u) if swap else (u, v)
    cov = np.zeros((H, W))
    for s in (np.arange(256) + 0.5) / 256.0 - 0.5:
        cross = -(no * (po + s) + c) / na  # where the line crosses this strip, along the exact axis
        inside = cross - (pa - 0.5) if na > 0.0 else (pa + 0.5) - cross
        cov += np.clip(inside, 0.0, 1.0)
    img = (i_out + (i_in - i_out) * cov / 256.0).astype(np.float32)
    if blur > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), blur, borderType=cv2.BORDER_REPLICATE)
    return img, np.array([n[0], n[1], c])


def _segment(line: np.ndarray, half: float = 55.0) -> np.ndarray:
    n = line[:2]
    t = np.array([-n[1], n[0]])
    p = -line[2] * n
    mid = p + ((np.array([W / 2.0, H / 2.0]) - p) @ t) * t
    return np.stack((mid - half * t, mid + half * t))


def _refine(img: np.ndarray, start: np.ndarray, seg: np.ndarray, settings=SYMMETRIC):
    out, ok, _w, _rms = refine_lines(img.reshape(-1), W, H, start[None].copy(), seg[None].copy(),
                                     np.ones(1, dtype=bool), settings)  # fmt: skip
    return out[0], bool(ok[0])


@pytest.mark.parametrize("angle", [0.0, 7.0, 21.0, 38.0, 52.0, 80.0, 97.0, 135.0, 200.0, 300.0])
def test_exact_on_box_filtered_edges_from_a_start_off_the_line(angle):
    """From a start 0.04 px and 0.1 deg off, the refined line is the true one within 0.01 px over
    the segment, at any angle (the row or column sums are the exact crossing for area coverage)."""
    for offset in (0.0, 0.3, 0.55):
        img, true = _edge_image(angle, offset)
        seg = _segment(true)
        a = np.radians(angle + 0.1)
        start = np.array([np.cos(a), np.sin(a), 0.0])
        start[2] = -(start[:2] @ seg.mean(axis=0)) + (true[:2] @ seg.mean(axis=0) + true[2]) + 0.04
        line, ok = _refine(img, start, seg)
        assert ok
        before = segment_line_error(start, seg)[1]
        err = segment_line_error(line, seg)[1]
        assert before > 0.03
        assert err <= 0.01, (angle, offset, err)


@pytest.mark.parametrize("angle", [3.0, 29.0, 61.0, 118.0])
def test_a_symmetric_blur_does_not_move_the_refined_line(angle):
    """A Gaussian blur of 1 px moves the refined line by at most 0.02 px (the sum of a blurred step
    over a window with flat ends is the sum of the step)."""
    img, true = _edge_image(angle, 0.2)
    blurred, _ = _edge_image(angle, 0.2, blur=1.0)
    seg = _segment(true)
    sharp_line, ok1 = _refine(img, true, seg)
    blur_line, ok2 = _refine(blurred, true, seg)
    assert ok1 and ok2
    pts = np.concatenate((seg, np.ones((2, 1))), axis=1)
    assert np.abs(pts @ blur_line - pts @ sharp_line).max() <= 0.02
    assert segment_line_error(blur_line, seg)[1] <= 0.02


def test_the_refined_line_is_a_contraction_of_its_start():
    """Two starts 0.03 px apart give refined lines within 0.003 px: the result depends on the image,
    hardly on where the passes left the line (no discrete choice per site)."""
    img, true = _edge_image(33.0, 0.1)
    seg = _segment(true)
    a, _ = _refine(img, true + np.array([0.0, 0.0, 0.015]), seg)
    b, _ = _refine(img, true - np.array([0.0, 0.0, 0.015]), seg)
    pts = np.concatenate((seg, np.ones((2, 1))), axis=1)
    assert np.abs(pts @ a - pts @ b).max() <= 0.003


def test_flat_image_and_short_segment_keep_the_input_line():
    """No contrast, or a segment of 2 rows: the input line is returned, not refined."""
    _, true = _edge_image(10.0, 0.0)
    flat = np.full((H, W), 90.0, dtype=np.float32)
    line, ok = _refine(flat, true, _segment(true))
    assert not ok and np.array_equal(line, true)
    img, _ = _edge_image(10.0, 0.0)
    line, ok = _refine(img, true, _segment(true, half=1.0))
    assert not ok and np.array_equal(line, true)


def test_tracker_with_refinement_on_renders(params, scene):
    """Noise-free renders: with ``refine`` the line error RMS stays within 0.03 px and no edge is
    lost (benchmarks/vision.py --only-refine: 0.013 px, 0.016 px without)."""
    tr = Tracker(params.camera.K, params.camera.width, params.camera.height, TrackerConfig(refine=True))
    rms = []
    for X in scene.poses(6):
        f = scene.frame(X)
        tr.reset()
        es = tr.track(f.res.image, predict_from_joints(params, f.q))
        for i in range(4):
            for j in range(2):
                if f.res.visible[i, j]:
                    assert es.valid[i, j]
                    ln = es.normal_pixel[i, j] / np.hypot(*es.normal_pixel[i, j, :2])
                    rms.append(segment_line_error(ln, f.res.segments[i, j])[0])
    rms = np.asarray(rms)
    assert rms.size >= 30
    assert float(np.sqrt(np.mean(rms**2))) <= 0.03
