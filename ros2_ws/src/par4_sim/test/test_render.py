"""The renderer: silhouettes exactly on model.md's edge lines, visibility, degradations, determinism."""

import math

import numpy as np
import pytest

from par4_description import igm, load_params, model_edges
from par4_description.geometry import random_poses
from par4_sim.edge_fit import fit_rendered_edges
from par4_sim.render import Renderer, RenderOptions

PARAMS = load_params()


def poses(n_random: int = 12, seed: int = 3) -> list[np.ndarray]:
    named = [PARAMS.start_pose, *PARAMS.scenarios.values()]
    return [np.asarray(x, dtype=float) for x in named] + list(
        random_poses(PARAMS, n_random, np.random.default_rng(seed))
    )


def render(X, options=None, t=0.0, params=PARAMS):
    r = Renderer(params, options)
    q = igm(params.robot, X)
    return r, q, r.render(q, X, t)


def test_result_shapes_and_ground_truth_are_the_model():
    X = PARAMS.start_pose
    r, q, res = render(X)
    assert res.image.shape == (480, 640) and res.image.dtype == np.uint8
    assert res.edges_pixel.shape == (4, 2, 3) and res.edges_camera.shape == (4, 2, 3)
    assert res.segments.shape == (4, 2, 2, 2) and res.visible.shape == (4, 2)
    me = model_edges(PARAMS, q, X)
    np.testing.assert_allclose(res.edges_pixel, me.n_p, atol=1e-12)
    np.testing.assert_allclose(res.edges_camera, me.n_c, atol=1e-12)
    assert res.visible.all()  # nominal start pose: every observed edge in view


@pytest.mark.parametrize("k", range(15))
def test_rendered_silhouettes_lie_on_the_model_lines(k):
    """The 0.5 crossings of the anti-aliased profile, read from the image, fit model.md's line to < 0.05 px."""
    X = poses()[k]
    r, q, res = render(X)
    fit = fit_rendered_edges(res.image, res, r)
    fitted = ~np.isnan(fit.error_px)
    assert fitted.sum() >= 6, f"only {fitted.sum()} edges clean enough to fit at X = {X}"
    assert np.nanmax(fit.error_px) < 0.05, fit.error_px
    assert np.nanmax(fit.normal_angle_deg) < 0.05  # same orientation too: interior on the negative side
    assert fit.samples[fitted].min() >= 20


def test_segments_lie_on_their_lines_inside_the_image():
    for X in poses(4):
        _, _, res = render(X)
        for i, j in zip(*np.nonzero(res.visible), strict=True):
            p = res.edges_pixel[i, j] / np.hypot(*res.edges_pixel[i, j, :2])
            ends = res.segments[i, j]
            np.testing.assert_allclose(ends @ p[:2] + p[2], 0.0, atol=1e-9)
            assert np.all(ends >= -1e-9) and np.all(ends <= [639 + 1e-9, 479 + 1e-9])


def test_legs_are_lighter_than_the_background():
    r, _, res = render(PARAMS.start_pose)
    img = res.image.astype(float)
    for i in range(4):
        p0, p1 = res.segments[i, 0]
        p = res.edges_pixel[i, 0] / np.hypot(*res.edges_pixel[i, 0, :2])
        mid = 0.5 * (p0 + p1)
        inside = np.rint(mid - 3.0 * p[:2]).astype(int)  # 3 px into the leg
        outside = np.rint(mid + 4.0 * p[:2]).astype(int)
        assert img[inside[1], inside[0]] > 160 and img[outside[1], outside[0]] < 70


def test_legs_leaving_the_image_are_not_visible():
    zoom = load_params(overrides={"camera.fx": 2600.0, "camera.fy": 2600.0})
    _, _, res = render(np.array([0.1, 0.1, -0.8, 0.0]), params=zoom)
    assert not res.visible.all() and res.visible.any()
    lost = ~res.visible
    assert np.all(res.visible_fraction[lost] < 0.5)
    for i, j in zip(*np.nonzero(res.visible), strict=True):
        assert np.all(res.segments[i, j] >= -1e-9) and np.all(res.segments[i, j] <= [639 + 1e-9, 479 + 1e-9])


def test_distractor_occludes_and_is_drawn_in_front():
    X = PARAMS.start_pose
    _, _, clean = render(X)
    found = False
    for t in np.linspace(0.0, 10.0, 201):
        _, _, res = render(X, RenderOptions(distractor=True), t)
        if np.any(res.visible_fraction < clean.visible_fraction - 0.02):
            found = True
            break
    assert found, "the distractor never crossed an observed edge in 10 s"
    assert np.count_nonzero(res.image == 200) > 500  # its flat grey, drawn over everything


def test_same_state_renders_the_same_and_results_are_independent():
    r = Renderer(PARAMS)
    q = igm(PARAMS.robot, PARAMS.start_pose)
    a = r.render(q, PARAMS.start_pose)
    a.image[:] = 0
    a.segments[:] = 0
    b = r.render(q, PARAMS.start_pose)
    assert b.image.max() > 0 and not np.all(b.segments == 0)
    c = Renderer(PARAMS).render(q, PARAMS.start_pose)
    assert np.array_equal(b.image, c.image)


def test_images_are_deterministic_for_a_seed():
    opts = dict(noise_sigma=4.0, blur_sigma=0.8, distractor=True, flicker_amplitude=0.1)
    X = np.array([0.05, -0.02, -0.85, math.radians(10.0)])
    q = igm(PARAMS.robot, X)

    def sequence(seed):
        r = Renderer(PARAMS, RenderOptions(seed=seed, **opts))
        return [r.render(q, X, t).image for t in (0.0, 0.01, 0.02)]

    a, b, c = sequence(7), sequence(7), sequence(8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[0], a[1])  # a new noise draw every frame
    assert not np.array_equal(sequence(None)[0], sequence(None)[0])


@pytest.mark.parametrize(
    "opts", [{}, {"noise_sigma": 3.0}, {"blur_sigma": 1.0}, {"noise_sigma": 3.0, "blur_sigma": 1.0, "gain": 1.2}]
)
def test_rendering_into_a_buffer_gives_the_same_image(opts):
    X = np.array([0.03, 0.02, -0.87, math.radians(-8.0)])
    q = igm(PARAMS.robot, X)
    a, b = Renderer(PARAMS, RenderOptions(seed=4, **opts)), Renderer(PARAMS, RenderOptions(seed=4, **opts))
    out = np.zeros((PARAMS.camera.height, PARAMS.camera.width), dtype=np.uint8)
    for t in (0.0, 0.01):  # twice: the second frame of the clean case comes from the cache
        ref = a.render(q, X, t).image
        res = b.render(q, X, t, out=out)
        assert res.image is out and np.array_equal(out, ref)
    with pytest.raises(ValueError, match="out must be"):
        b.render(q, X, 0.0, out=np.zeros((480, 640), dtype=np.float32))
    with pytest.raises(ValueError, match="out must be"):
        b.render(q, X, 0.0, out=np.zeros((640, 480), dtype=np.uint8))


def test_noise_has_the_requested_sigma():
    X = PARAMS.start_pose
    _, _, clean = render(X)
    _, _, noisy = render(X, RenderOptions(noise_sigma=5.0, seed=1))
    diff = noisy.image.astype(float) - clean.image.astype(float)
    assert abs(diff.mean()) < 0.1
    assert diff.std() == pytest.approx(5.0, rel=0.05)


def test_gain_and_offset_change_the_illumination():
    X = PARAMS.start_pose
    _, _, clean = render(X)
    _, _, lit = render(X, RenderOptions(gain=1.2, offset=-20.0))
    expected = np.clip(np.rint(1.2 * clean.image.astype(float) - 20.0), 0, 255)
    assert np.max(np.abs(lit.image - expected)) <= 1.0


def test_blur_smooths_but_keeps_the_leg_contrast():
    X = PARAMS.start_pose
    _, _, clean = render(X)
    _, _, blurred = render(X, RenderOptions(blur_sigma=1.5))
    g_clean = np.abs(np.diff(clean.image.astype(float), axis=1)).max()
    g_blur = np.abs(np.diff(blurred.image.astype(float), axis=1)).max()
    assert g_blur < 0.6 * g_clean
    assert blurred.image.max() > 190


@pytest.mark.parametrize(
    ("q", "X"),
    [(np.zeros(3), np.zeros(4)), (np.full(4, np.nan), PARAMS.start_pose), (np.zeros(4), np.array([0, 0, np.inf, 0]))],
)
def test_bad_input_raises(q, X):
    with pytest.raises(ValueError):
        Renderer(PARAMS).render(q, X)


@pytest.mark.parametrize("field", ["noise_sigma", "blur_sigma", "gain", "flicker_amplitude"])
def test_bad_options_are_refused(field):
    with pytest.raises(ValueError, match=field):
        Renderer(PARAMS, RenderOptions(**{field: -1.0}))


def test_silhouettes_with_a_tilted_camera():
    """A camera rolled, pitched and yawed (not looking straight up): the edges still lie on the model's lines."""
    rpy = np.radians([12.0, -8.0, 25.0])
    from par4_description.params import rpy_to_matrix

    z_c = rpy_to_matrix(rpy)[:, 2]
    position = np.array([0.0, 0.0, -0.55]) - 2.6 * z_c
    tilted = load_params(overrides={"camera.rpy_deg": [12.0, -8.0, 25.0], "camera.position": position.tolist()})
    for X in poses(3):
        r, q, res = render(X, params=tilted)
        me = model_edges(tilted, q, X)
        np.testing.assert_allclose(res.edges_pixel, me.n_p, atol=1e-12)
        fit = fit_rendered_edges(res.image, res, r)
        assert np.sum(~np.isnan(fit.error_px)) >= 5
        assert np.nanmax(fit.error_px) < 0.05
