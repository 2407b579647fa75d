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


def _shaded_leg_image(n: np.ndarray, c: float, blur: float = 0.0) -> np.ndarray:
    """The renderer's leg profile across the half-plane n . p + c < 0: coverage anti-aliasing, grey
    178 within 1 px of the silhouette, then brighter inwards (+20 grey levels per px), background 50."""
    import cv2

    v, u = np.mgrid[0:480, 0:640].astype(float)
    d = n[0] * u + n[1] * v + c
    cov = np.clip(0.5 - d, 0.0, 1.0)
    leg = 178.0 + 20.0 * np.clip(-d - 1.0, 0.0, 4.0)
    img = (50.0 + cov * (leg - 50.0)).astype(np.float32)
    return cv2.GaussianBlur(img, (0, 0), blur) if blur > 0 else img


@pytest.mark.parametrize("angle_deg", [2.0, 7.0, 30.0, 43.0, 100.0, 187.0])
def test_rim_refinement_removes_the_shading_bias(angle_deg):
    """Edges a little off the pixel axes, so that the sites see every sub-pixel phase."""
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a)])
    centre = np.array([320.0, 240.0])
    d = np.array([-n[1], n[0]])
    search = SiteSearch(5.0, 1.0, 2.0, 2.5)
    line = np.array([[n[0], n[1], -(n @ centre)]])
    err_c, err_r = [], []
    for phase in np.linspace(0.0, 1.0, 11)[:-1]:
        c = -(n @ centre) - phase
        img = _shaded_leg_image(n, c).reshape(-1)
        sites = (centre[None, :] + np.linspace(-60, 60, 48)[:, None] * d[None, :])[None]
        plain = search(img, 640, 480, line, sites)
        refined = search(img, 640, 480, line, sites, rim_level=np.array([178.0]))
        assert plain.found.all() and refined.found.all()
        err_c += list(plain.points[0] @ n + c)
        err_r += list(refined.points[0] @ n + c)
        # The rim level measured on the image is the silhouette grey.
        assert np.median(plain.rim_value[plain.rim_ok]) == pytest.approx(178.0, abs=1.0)
        assert plain.sharpness[0] >= SiteSearch.SHARP
    err_c, err_r = np.array(err_c), np.array(err_r)
    assert err_c.mean() < -0.015  # the centroid is pulled inwards (negative side) by the shading
    assert abs(err_r.mean()) < 0.01 and np.abs(err_r).max() < 0.1  # per site: the phase of oblique rows


def test_rim_refinement_is_not_used_on_a_blurred_edge():
    n = np.array([1.0, 0.0])
    img = _shaded_leg_image(n, -320.3, blur=1.0).reshape(-1)
    sites = np.stack((np.full(30, 320.3), np.linspace(150, 330, 30)), axis=1)[None]
    search = SiteSearch(5.0, 1.0, 2.0, 2.5)
    line = np.array([[1.0, 0.0, -320.3]])
    plain = search(img, 640, 480, line, sites)
    refined = search(img, 640, 480, line, sites, rim_level=np.array([178.0]))
    assert plain.sharpness[0] < SiteSearch.SHARP
    assert np.array_equal(plain.points, refined.points)


def _rimless_leg_image(n: np.ndarray, c: float, rise: float = 40.0) -> np.ndarray:
    """A leg shaded without a flat rim across the half-plane n . p + c < 0: grey 120 at the silhouette,
    ``rise`` grey levels brighter per px inwards (over 4 px), each pixel shaded by the level at its
    centre's depth and anti-aliased by coverage (as the renderer), background 50."""
    v, u = np.mgrid[0:480, 0:640].astype(float)
    d = n[0] * u + n[1] * v + c
    cov = np.clip(0.5 - d, 0.0, 1.0)
    leg = 120.0 + rise * np.clip(-d, 0.0, 4.0)
    return (50.0 + cov * (leg - 50.0)).astype(np.float32)


@pytest.mark.parametrize("angle_deg", [3.0, 17.0, 38.0, 100.0, 200.0])
def test_rim_level_follows_a_leg_shaded_without_a_flat_rim(angle_deg):
    """The flat rim level puts such an edge inwards; with the rise measured on the leg (rim_slope) the
    edge is found within a few hundredths of a pixel on average over the sub-pixel phases."""
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a)])
    centre = np.array([320.0, 240.0])
    d = np.array([-n[1], n[0]])
    line = np.array([[n[0], n[1], -(n @ centre)]])
    sites = (centre[None, :] + np.linspace(-60, 60, 48)[:, None] * d[None, :])[None]
    err = {True: [], False: []}
    for phase in np.linspace(0.0, 1.0, 8, endpoint=False):
        c = -(n @ centre) - phase
        img = _rimless_leg_image(n, c).reshape(-1)
        for slope in (True, False):
            search = SiteSearch(5.0, 1.0, 2.0, 2.5, rim_slope=slope)
            first = search(img, 640, 480, line, sites)  # the rim level as the tracker measures it
            level = np.array([np.median(first.rim_value[first.rim_ok])])
            found = search(img, 640, 480, line, sites, rim_level=level)
            assert found.found.all()
            err[slope] += list(found.points[0] @ n + c)
    flat, sloped = np.mean(err[False]), np.mean(err[True])
    assert flat < -0.1, flat  # inwards
    assert abs(sloped) < 0.05, sloped


def test_rim_level_of_a_flat_rim_is_not_sloped():
    """The default renders' profile (1 px flat rim, then +20 grey levels per px): the same points with
    and without rim_slope."""
    n = np.array([np.cos(0.3), np.sin(0.3)])
    centre = np.array([320.0, 240.0])
    line = np.array([[n[0], n[1], -(n @ centre)]])
    sites = (centre[None, :] + np.linspace(-60, 60, 48)[:, None] * np.array([-n[1], n[0]])[None, :])[None]
    img = _shaded_leg_image(n, -(n @ centre) - 0.3).reshape(-1)
    on, off = (SiteSearch(5.0, 1.0, 2.0, 2.5, rim_slope=s)(img, 640, 480, line, sites, rim_level=np.array([178.0]))
               for s in (True, False))  # fmt: skip
    assert np.array_equal(on.points, off.points) and np.array_equal(on.sharpness, off.sharpness)
