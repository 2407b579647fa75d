"""The core pieces on synthetic data: robust line fit, sub-pixel edge search, line error."""

from __future__ import annotations

import numpy as np
import pytest

from par4_vision.edges import segment_line_error
from par4_vision.linefit import fit_lines
from par4_vision.sampling import SiteSearch


def _points_on_line(n: np.ndarray, c: float, t: np.ndarray) -> np.ndarray:
    """Points p with n . p + c = 0 (n unit), at abscissae t along the line."""
    d = np.array([-n[1], n[0]])
    return (-c * n)[None, :] + t[:, None] * d[None, :]


def test_fit_recovers_a_line_exactly():
    n = np.array([0.6, 0.8])
    pts = _points_on_line(n, -250.0, np.linspace(-80, 80, 40))
    fit = fit_lines(pts[None], np.ones((1, 40), bool), reference=n[None])
    assert np.allclose(fit.lines[0], [0.6, 0.8, -250.0], atol=1e-9)
    assert fit.count[0] == 40 and fit.residual[0] < 1e-9


def test_fit_rejects_outliers_and_keeps_the_side():
    rng = np.random.default_rng(0)
    n = np.array([-0.8, 0.6])
    pts = _points_on_line(n, 120.0, np.linspace(-60, 60, 64)) + rng.normal(0, 0.1, (64, 1)) * n
    bad = rng.choice(64, 12, replace=False)
    pts[bad] += 3.0 * n  # 19 % of the sites on another border 3 px away
    ref = np.array([-n[0], -n[1], 0.0])  # the reference points the other way: the fit must follow it
    fit = fit_lines(pts[None], np.ones((1, 64), bool), reference=ref[None], iterations=3)
    line = fit.lines[0]
    assert line[:2] @ ref[:2] > 0.999
    # Distance of the true line from the fit over the sampled extent: far below the 3 px outliers.
    seg = _points_on_line(n, 120.0, np.array([-60.0, 60.0]))
    rms, mx = segment_line_error(line, seg)
    assert mx < 0.1
    assert not fit.inliers[0, bad].any() and fit.count[0] == 52
    assert 0.05 < fit.residual[0] < 0.2


def test_fit_from_the_search_origin_ignores_a_close_parallel_border():
    """Half the sites on a border 2 px away would fool a plain least-squares start."""
    n = np.array([0.0, 1.0])
    t = np.linspace(-50, 50, 60)
    pts = _points_on_line(n, -100.0, t)
    pts[:25, 1] += 2.0  # 42 % outliers, all on one side and one end
    origin = np.array([[0.0, 1.0, -100.3]])
    fit = fit_lines(pts[None], np.ones((1, 60), bool), reference=origin, initial=origin)
    assert abs(fit.lines[0, 2] + 100.0) < 0.02 and abs(fit.lines[0, 0]) < 1e-3
    assert fit.count[0] == 35


def test_fit_handles_empty_and_tiny_edges():
    pts = np.zeros((3, 10, 2))
    mask = np.zeros((3, 10), bool)
    mask[1, 0] = True
    mask[2, :2] = True
    pts[2, 1] = [1.0, 0.0]
    fit = fit_lines(pts, mask)
    assert np.all(np.isfinite(fit.lines)) and np.all(np.isfinite(fit.residual))
    assert fit.count[0] == 0 and fit.count[1] <= 1
    assert np.all(fit.lines[:2] == 0.0)
    assert fit.count[2] == 2 and abs(abs(fit.lines[2, 1]) - 1.0) < 1e-9


def test_segment_line_error_is_the_rms_of_a_linear_distance():
    # The line v = 0; the segment from (0, 1) to (10, 3): distances 1 and 3 ->
    # RMS = sqrt((1 + 3 + 9) / 3) = sqrt(13 / 3), max 3.
    rms, mx = segment_line_error(np.array([0.0, 2.0, 0.0]), np.array([[0.0, 1.0], [10.0, 3.0]]))
    assert rms == pytest.approx(np.sqrt(13.0 / 3.0)) and mx == pytest.approx(3.0)


def _step_image(n: np.ndarray, c: float, inside: float = 180.0, outside: float = 50.0) -> np.ndarray:
    """640 x 480 image of the half-plane n . p + c < 0 at grey ``inside``, coverage-anti-aliased."""
    v, u = np.mgrid[0:480, 0:640].astype(float)
    d = n[0] * u + n[1] * v + c
    cov = np.clip(0.5 - d, 0.0, 1.0)
    return (outside + cov * (inside - outside)).astype(np.float32)


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 71.0, 90.0, 135.0, 200.0, 300.0])
def test_site_search_locates_a_flat_step_to_a_few_hundredths(angle_deg):
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a)])
    centre = np.array([320.0, 240.0])
    c = -(n @ centre) - 0.37  # edge 0.37 px off the centre along n
    img = _step_image(n, c)
    d = np.array([-n[1], n[0]])
    sites = centre[None, :] + np.linspace(-60, 60, 48)[:, None] * d[None, :] + 1.3 * n  # origin 1.3 px outwards
    origin = np.array([[n[0], n[1], -(n @ (centre + 1.3 * n))]])
    found = SiteSearch(5.0, 1.0, 2.0, 2.5)(img.reshape(-1), 640, 480, origin, sites[None])
    assert found.found.all() and found.inside.all()
    dist = found.points[0] @ n + c
    assert np.abs(dist).max() < 0.06
    assert np.allclose(found.contrast, 130.0, atol=1.0)


def test_site_search_refuses_the_wrong_polarity_and_flat_profiles():
    n = np.array([1.0, 0.0])
    img = _step_image(n, -320.5, inside=50.0, outside=180.0)  # dark inside: wrong polarity
    sites = np.stack((np.full(20, 320.5), np.linspace(100, 300, 20)), axis=1)[None]
    found = SiteSearch(5.0, 1.0, 2.0, 2.5)(img.reshape(-1), 640, 480, np.array([[1.0, 0.0, -320.5]]), sites)
    assert not found.found.any()
    flat = np.full((480, 640), 90.0, np.float32)
    found = SiteSearch(5.0, 1.0, 2.0, 2.5)(flat.reshape(-1), 640, 480, np.array([[1.0, 0.0, -320.5]]), sites)
    assert not found.found.any()


def test_site_search_marks_sites_whose_profile_leaves_the_image():
    img = np.zeros((480, 640), np.float32)
    sites = np.array([[[2.0, 100.0], [320.0, 100.0], [637.0, 200.0]]])
    found = SiteSearch(5.0, 1.0, 2.0, 2.5)(img.reshape(-1), 640, 480, np.array([[1.0, 0.0, -2.0]]), sites)
    assert list(found.inside[0]) == [False, True, False]
