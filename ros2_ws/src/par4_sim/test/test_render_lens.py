"""The renderer through a plumb_bob lens: curved silhouettes whose undistorted 0.5 level is the model's line."""

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import random_poses
from par4_sim.edge_fit import fit_rendered_edges
from par4_sim.lens import distort_pixels, lens_map, undistort_pixels
from par4_sim.render import Renderer

PARAMS = load_params()
LENSES = {
    "k1 -0.05": [-0.05, 0.0, 0.0, 0.0, 0.0],
    "strong, tangential": [-0.3, 0.1, 0.002, -0.001, 0.02],
    "pincushion": [0.15, 0.0, 0.0, 0.0, 0.0],
}


def lens_params(D):
    return load_params(overrides={"camera.distortion": D})


def poses(n=12, seed=3):
    """The poses of test_render's pinhole silhouette test (where every fitted edge is clean)."""
    named = [np.asarray(x, dtype=float) for x in [PARAMS.start_pose, *PARAMS.scenarios.values()]]
    return named + list(random_poses(PARAMS, n, np.random.default_rng(seed)))


@pytest.mark.parametrize("lens", list(LENSES))
def test_rendered_edges_re_undistorted_lie_on_the_model_lines(lens):
    params = lens_params(LENSES[lens])
    r = Renderer(params)
    for X in poses():
        res = r.render(igm(params.robot, X), X)
        fit = fit_rendered_edges(res.image, res, r)
        fitted = ~np.isnan(fit.error_px)
        assert fitted.sum() >= 6, f"only {fitted.sum()} edges fitted at X = {X}"
        assert np.nanmax(fit.error_px) < 0.05, fit.error_px
        assert np.nanmax(fit.normal_angle_deg) < 0.05
        assert fit.samples[fitted].min() >= 20


def test_silhouettes_curve_in_the_image_where_the_lens_puts_them():
    """Along each edge the image is leg 1.5 px inside the distorted curve and not leg 1.5 px outside
    it (background or another solid), where the pinhole line is up to more than 1.2 px away."""
    params = lens_params(LENSES["strong, tangential"])
    r = Renderer(params)
    X = np.array([0.1, 0.1, -0.9, np.radians(-25.0)])
    res = r.render(igm(params.robot, X), X)
    img = res.image.astype(float)
    moved = []
    for i in range(4):
        for j in range(2):
            n = res.edges_pixel[i, j] / np.hypot(*res.edges_pixel[i, j, :2])
            p0, p1 = res.segments[i, j]
            s = np.linspace(0.2, 0.8, 30)[:, None]
            on_line = p0 + s * (p1 - p0)
            for sign, test in ((-1.0, lambda g: g > 150.0), (1.0, lambda g: g < 140.0)):  # leg inside, not leg outside
                uv = distort_pixels(params.camera, on_line + sign * 1.5 * n[:2])  # ~1.5 px in the image
                g = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
                assert test(g).mean() > 0.9, (i, j, sign, g)
            moved.append(np.abs((distort_pixels(params.camera, on_line) - on_line) @ n[:2]).max())
    assert max(moved) > 1.2, moved


def test_zero_distortion_is_the_pinhole_image_bit_for_bit():
    zero = lens_params([0.0] * 5)
    for X in poses(3):
        q = igm(PARAMS.robot, X)
        assert np.array_equal(Renderer(zero).render(q, X).image, Renderer(PARAMS).render(q, X).image)


def test_the_lens_kernel_with_a_negligible_lens_matches_the_exact_kernel():
    """The per-pixel kernel (coverage from each pixel's undistorted position) against the analytic
    row-span kernel: a lens of k1 = 1e-12 moves nothing by more than 1e-12 px."""
    tiny = lens_params([1e-12, 0.0, 0.0, 0.0, 0.0])
    lensed, pinhole = Renderer(tiny), Renderer(PARAMS)
    assert lensed._lens is not None and pinhole._lens is None
    for X in poses(4):
        q = igm(PARAMS.robot, X)
        a = lensed.render(q, X).image.astype(int)
        b = pinhole.render(q, X).image.astype(int)
        assert np.abs(a - b).max() <= 1 and np.count_nonzero(a != b) < 0.002 * a.size
        assert np.count_nonzero(b != pinhole.background) > 5000  # the robot is drawn


def test_lens_map_inverts_the_lens():
    cam = lens_params(LENSES["strong, tangential"]).camera
    m = lens_map(cam)
    vv, uu = np.mgrid[0:480:7, 0:640:7]
    np.testing.assert_allclose(distort_pixels(cam, m.undistorted[vv, uu]), np.stack((uu, vv), -1), atol=1e-8)
    np.testing.assert_allclose(undistort_pixels(cam, np.stack((uu, vv), -1).astype(float)), m.undistorted[vv, uu],
                               atol=1e-8)  # fmt: skip
    # J_g against finite differences of the map
    J = m.jac.reshape(480, 640, 2, 2)
    du = (m.undistorted[100:300, 101:401] - m.undistorted[100:300, 99:399]) / 2.0
    dv = (m.undistorted[101:301, 100:400] - m.undistorted[99:299, 100:400]) / 2.0
    np.testing.assert_allclose(J[100:300, 100:400, :, 0], du, atol=1e-5)
    np.testing.assert_allclose(J[100:300, 100:400, :, 1], dv, atol=1e-5)


def test_edges_leaving_the_image_end_on_its_border_through_the_lens():
    zoom = load_params(overrides={"camera.fx": 2600.0, "camera.fy": 2600.0, "camera.distortion": [-0.4, 0, 0, 0, 0]})
    X = np.array([0.1, 0.1, -0.8, 0.0])
    res = Renderer(zoom).render(igm(zoom.robot, X), X)
    partly = (res.visible_fraction > 0.05) & (res.visible_fraction < 0.95)
    assert partly.any() and res.visible.any()
    for i, j in zip(*np.nonzero(partly), strict=True):
        ends = distort_pixels(zoom.camera, res.segments[i, j])
        border = np.minimum(np.minimum(ends[:, 0], 639.0 - ends[:, 0]), np.minimum(ends[:, 1], 479.0 - ends[:, 1]))
        assert border.min() == pytest.approx(0.0, abs=0.01), ends  # one end is where the edge leaves the image
        assert border.max() >= -0.01


@pytest.mark.parametrize("D", [[-3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.5, 0.0]])
def test_a_folding_lens_is_refused_naming_the_key(D):
    with pytest.raises(ValueError, match="camera.distortion"):
        Renderer(lens_params(D))


def test_image_options_through_the_lens():
    """Shading and motion blur work through the lens kernel too; with them off the lens image is unchanged."""
    from par4_sim.image_options import ImageOptions

    params = lens_params(LENSES["k1 -0.05"])
    X = np.asarray(PARAMS.start_pose, dtype=float)
    q = igm(params.robot, X)
    plain = Renderer(params).render(q, X)
    off = Renderer(params, image=ImageOptions(light_angle=40.0, motion_blur_samples=3)).render(q, X, qdot=np.ones(4))
    assert np.array_equal(off.image, plain.image)
    shaded = Renderer(params, image=ImageOptions(shading=0.6)).render(q, X)
    inside = []
    for i in range(4):
        for j in range(2):
            n = plain.edges_pixel[i, j] / np.hypot(*plain.edges_pixel[i, j, :2])
            p0, p1 = plain.segments[i, j]
            uv = distort_pixels(params.camera, p0 + np.linspace(0.3, 0.7, 10)[:, None] * (p1 - p0) - 1.5 * n[:2])
            rc = np.rint(uv[:, ::-1]).astype(int)
            inside.append(shaded.image[rc[:, 0], rc[:, 1]] / plain.image[rc[:, 0], rc[:, 1]])
    assert np.median(inside) < 0.9  # darker towards the silhouettes
    blurred = Renderer(params, image=ImageOptions(motion_blur_exposure=0.01)).render(q, X, qdot=np.ones(4))
    assert np.count_nonzero(blurred.image != plain.image) > 1000
