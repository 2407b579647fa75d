"""Harder images (ImageOptions): each option changes the image as it says, off is the plain image, bad values
refused."""

import dataclasses
import math

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import fgm, random_poses
from par4_sim.image_options import ImageOptions, background_extra
from par4_sim.node_params import IMAGE_NAMES, RUNTIME, SCHEMA, check_value, sim_config_from
from par4_sim.render import Renderer, RenderOptions, render

PARAMS = load_params()
X0 = np.array([0.05, -0.03, -0.85, math.radians(10.0)])
Q0 = igm(PARAMS.robot, X0)
QDOT = np.array([1.0, 1.0, -1.0, -1.0])  # [rad/s]


def poses():
    return [X0, np.asarray(PARAMS.start_pose, dtype=float), np.asarray(PARAMS.scenarios["general"], dtype=float)]


def edge_point(res, i, j, inward=0.0, s=0.5):
    """Pixel (row, col) at fraction s along edge (i, j), ``inward`` px into the leg."""
    n = res.edges_pixel[i, j] / np.hypot(*res.edges_pixel[i, j, :2])
    p0, p1 = res.segments[i, j]
    p = p0 + s * (p1 - p0) - inward * n[:2]
    return int(round(p[1])), int(round(p[0]))


# Every option off, but with its other fields moved away from their defaults: still the plain image.
OFF = ImageOptions(light_angle=30.0, background_texture_scale=20.0, background_gradient_angle=45.0,
                   motion_blur_samples=3, lighting_drift_period=3.0, occluder_center=(100.0, 100.0),
                   occluder_size=(80.0, 10.0), occluder_angle=20.0, occluder_grey=250.0, texture_seed=7)  # fmt: skip


@pytest.mark.parametrize("opts", [{}, {"noise_sigma": 3.0, "blur_sigma": 0.8, "seed": 2}, {"distractor": True}])
def test_every_option_off_is_the_plain_image_bit_for_bit(opts):
    for image in (None, ImageOptions(), OFF):
        a, b = Renderer(PARAMS, RenderOptions(**opts), image=image), Renderer(PARAMS, RenderOptions(**opts))
        for k, X in enumerate(poses()):
            q = igm(PARAMS.robot, X)
            ra, rb = a.render(q, X, 0.3 * k, qdot=QDOT), b.render(q, X, 0.3 * k)
            assert np.array_equal(ra.image, rb.image)
            assert np.array_equal(ra.visible_fraction, rb.visible_fraction)


def lambert(res, rc, s, angle_deg):
    """Expected factor at pixel (row, col) of leg i: x from the distances to edges 1 and 2."""
    u, v = rc[1], rc[0]
    out = []
    for i in range(4):
        d0, d1 = (float(res.edges_pixel[i, j] @ [u, v, 1.0] / np.hypot(*res.edges_pixel[i, j, :2])) for j in (0, 1))
        if d0 < 0 and d1 < 0:
            x = (d1 - d0) / -(d0 + d1)
            a = math.radians(angle_deg)
            out.append((1 - s) + s * max(0.0, x * math.sin(a) + math.sqrt(1 - x * x) * math.cos(a)))
    assert len(out) == 1
    return out[0]


def test_shading_darkens_towards_the_silhouettes_and_follows_the_light():
    plain = Renderer(PARAMS).render(Q0, X0)
    lit = Renderer(PARAMS, image=ImageOptions(shading=0.6)).render(Q0, X0)
    side = Renderer(PARAMS, image=ImageOptions(shading=0.6, light_angle=60.0)).render(Q0, X0)
    a, b, c = (r.image.astype(float) for r in (plain, lit, side))
    for i in range(4):
        for j in range(2):
            for depth in (1.5, 2.5, 3.5):  # pixels fully inside the leg
                rc = edge_point(plain, i, j, inward=depth)
                f, f_side = lambert(plain, rc, 0.6, 0.0), lambert(plain, rc, 0.6, 60.0)
                assert b[rc] == pytest.approx(a[rc] * f, abs=1.0) and c[rc] == pytest.approx(a[rc] * f_side, abs=1.0)
            # 1.5 px inside, x is about 0.75 (legs are about 12 px wide): clearly darker
            assert lambert(plain, edge_point(plain, i, j, inward=1.5), 0.6, 0.0) < 0.9
        # oblique light (towards edge 2): edge 1's side darker than edge 2's
        assert c[edge_point(plain, i, 0, inward=2.0)] < c[edge_point(plain, i, 1, inward=2.0)] - 20.0
    plates = (plain.image > 120) & (plain.image < 145) & (lit.image == plain.image)
    assert plates.sum() > 2000  # flat solids (the nacelle plates) are not shaded


def test_background_texture_and_gradient():
    tex = ImageOptions(background_texture=8.0, background_texture_scale=4.0, texture_seed=3)
    r0, r1 = Renderer(PARAMS), Renderer(PARAMS, image=tex)
    bg0, bg1 = r0.background.astype(float), r1.background.astype(float)
    diff = bg1 - bg0
    assert 7.0 < diff.std() < 9.0 and abs(diff.mean()) < 1.0
    assert np.array_equal(Renderer(PARAMS, image=tex).background, r1.background)  # the seed fixes it
    other = Renderer(PARAMS, image=dataclasses.replace(tex, texture_seed=4)).background
    assert not np.array_equal(other, r1.background)
    # neighbours 4 px apart are correlated (feature size), 40 px apart not
    assert np.corrcoef(diff[:, :-4].ravel(), diff[:, 4:].ravel())[0, 1] > 0.5
    assert abs(np.corrcoef(diff[:, :-40].ravel(), diff[:, 40:].ravel())[0, 1]) < 0.1
    # the legs' interiors are untouched
    res0, res1 = r0.render(Q0, X0), r1.render(Q0, X0)
    inner = [edge_point(res0, i, j, inward=3.0, s=s) for i in range(4) for j in range(2) for s in (0.3, 0.5, 0.7)]
    assert all(res0.image[p] == res1.image[p] for p in inner)
    # a gradient of 40 grey levels from left to right, then from top to bottom
    g = background_extra(ImageOptions(background_gradient=40.0), 640, 480)
    assert g[:, -1].mean() - g[:, 0].mean() == pytest.approx(40.0) and np.ptp(g[:, 0]) == 0.0
    g = background_extra(ImageOptions(background_gradient=40.0, background_gradient_angle=90.0), 640, 480)
    assert g[-1].mean() - g[0].mean() == pytest.approx(40.0) and np.ptp(g[0]) < 1e-12
    graded = Renderer(PARAMS, image=ImageOptions(background_gradient=40.0)).background.astype(float)
    assert (graded - bg0)[:, -1].mean() - (graded - bg0)[:, 0].mean() == pytest.approx(40.0, abs=1.0)


def test_motion_blur_is_the_mean_over_the_exposure():
    opts = ImageOptions(motion_blur_exposure=0.02, motion_blur_samples=4)
    blurred = Renderer(PARAMS, image=opts).render(Q0, X0, qdot=QDOT)
    still = Renderer(PARAMS).render(Q0, X0)
    # the oracle: 4 still renders at s = -7.5, -2.5, 2.5, 7.5 ms, averaged and rounded
    r = Renderer(PARAMS)
    acc = np.zeros(still.image.shape)
    for s in (-0.0075, -0.0025, 0.0025, 0.0075):
        q = Q0 + QDOT * s
        acc += r.render(q, fgm(PARAMS.robot, q, X0)).image
    assert np.array_equal(blurred.image, np.floor(acc / 4.0 + 0.5).astype(np.uint8))
    assert np.count_nonzero(blurred.image != still.image) > 2000
    # the ground truth is the frame's (the exposure's middle)
    assert np.array_equal(blurred.edges_pixel, still.edges_pixel)
    # a still robot, or no exposure: no blur
    assert np.array_equal(Renderer(PARAMS, image=opts).render(Q0, X0, qdot=np.zeros(4)).image, still.image)
    assert np.array_equal(Renderer(PARAMS, image=opts).render(Q0, X0).image, still.image)
    # twice the exposure: a wider smear (more partly covered pixels)
    longer = Renderer(PARAMS, image=dataclasses.replace(opts, motion_blur_exposure=0.04)).render(Q0, X0, qdot=QDOT)
    assert np.count_nonzero(longer.image != still.image) > 1.3 * np.count_nonzero(blurred.image != still.image)
    with pytest.raises(ValueError, match="qdot"):
        Renderer(PARAMS, image=opts).render(Q0, X0, qdot=np.array([1.0, np.nan, 0.0, 0.0]))


def test_lighting_drift_is_a_slow_gain_and_offset():
    drift = ImageOptions(lighting_drift_gain=0.3, lighting_drift_offset=12.0, lighting_drift_period=8.0)
    r = Renderer(PARAMS, image=drift)
    assert np.array_equal(r.render(Q0, X0, 0.0).image, Renderer(PARAMS).render(Q0, X0).image)  # sin(0) = 0
    for t in (1.0, 2.0, 5.0):
        s = math.sin(2.0 * math.pi * t / 8.0)
        expected = Renderer(PARAMS, RenderOptions(gain=1.0 + 0.3 * s, offset=12.0 * s)).render(Q0, X0).image
        assert np.array_equal(r.render(Q0, X0, t).image, expected)
    a, b = r.render(Q0, X0, 2.0).image, r.render(Q0, X0, 6.0).image  # brightest, darkest
    assert a.mean() > 1.4 * b.mean()


@pytest.mark.parametrize("shape", ["disc", "rect"])
def test_occluder_covers_part_of_a_leg_and_its_edges_lose_that_part(shape):
    still = Renderer(PARAMS).render(Q0, X0)
    p0, p1 = still.segments[0, 0]
    centre = tuple(0.5 * (p0 + p1))  # over the middle of leg 1's edge 1
    occ = ImageOptions(occluder=shape, occluder_center=centre, occluder_size=(30.0, 30.0), occluder_grey=20.0)
    res = Renderer(PARAMS, image=occ).render(Q0, X0)
    img = res.image
    cu, cv = int(round(centre[0])), int(round(centre[1]))
    assert np.all(img[cv - 8 : cv + 9, cu - 8 : cu + 9] == 20)
    far = np.ones(img.shape, dtype=bool)
    far[cv - 25 : cv + 26, cu - 25 : cu + 26] = False
    assert np.array_equal(img[far], still.image[far])
    # the anti-aliased border: grey levels between the occluder's and the background's on the ring
    ring = img[cv, cu + 15 - 3 : cu + 15 + 4]
    assert ring.min() == 20 and ring.max() >= still.image[cv, cu + 18] - 1
    # edge (1, 1) loses its crossing through the centre: the disc's diameter, the square's 30 / max(|t_u|, |t_v|)
    length = np.linalg.norm(p1 - p0)
    t = (p1 - p0) / length
    chord = 30.0 if shape == "disc" else 30.0 / np.abs(t).max()
    full = length / still.visible_fraction[0, 0]  # fractions are of the whole projected edge (one piece here)
    assert still.visible_fraction[0, 0] - res.visible_fraction[0, 0] == pytest.approx(chord / full, abs=0.5 / full)
    seg = res.segments[0, 0]
    assert min(np.linalg.norm(seg - np.array(centre), axis=1)) >= 14.0  # the longest piece ends at the border
    assert res.visible_fraction[1:].tolist() == still.visible_fraction[1:].tolist()


def test_occluder_through_a_lens_hides_the_edge_where_the_image_shows_it_hidden():
    from par4_sim.lens import distort_pixels

    lens = load_params(overrides={"camera.distortion": [-0.3, 0.1, 0.0, 0.0, 0.0]})
    still = Renderer(lens).render(Q0, X0)
    mid = distort_pixels(lens.camera, 0.5 * (still.segments[0, 0, 0] + still.segments[0, 0, 1]))
    occ = ImageOptions(occluder="disc", occluder_center=tuple(mid), occluder_size=(30.0, 30.0))
    res = Renderer(lens, image=occ).render(Q0, X0)
    ends = distort_pixels(lens.camera, res.segments[0, 0])
    assert np.min(np.linalg.norm(ends - mid, axis=1)) == pytest.approx(15.0, abs=0.3)
    assert res.visible_fraction[0, 0] < still.visible_fraction[0, 0] - 0.05


def test_the_render_function_takes_a_pose_or_joints():
    image = ImageOptions(shading=0.4)
    a = render(PARAMS, X0, image=image)
    b = render(PARAMS, q=Q0, image=image)
    c = Renderer(PARAMS, image=image).render(Q0, X0)
    assert np.array_equal(a.image, c.image) and np.array_equal(b.image, c.image)
    with pytest.raises(ValueError, match="pose X or the joints q"):
        render(PARAMS)


BAD = {
    "shading": [-0.1, 1.5, math.nan], "light_angle": [95.0, math.inf], "background_texture": [-1.0],
    "background_texture_scale": [0.0], "background_gradient": [300.0], "motion_blur_exposure": [-0.01, 2.0],
    "motion_blur_samples": [1, 2.5, True], "lighting_drift_gain": [1.0, -0.2], "lighting_drift_period": [0.0],
    "occluder": ["triangle", ""], "occluder_center": [(1.0,), (math.nan, 0.0)], "occluder_size": [(0.0, 5.0)],
    "occluder_grey": [256.0, -1.0], "texture_seed": [-1],
}  # fmt: skip


@pytest.mark.parametrize(("name", "value"), [(k, v) for k, vs in BAD.items() for v in vs])
def test_bad_values_are_refused_naming_the_field(name, value):
    with pytest.raises(ValueError, match=f"ImageOptions.{name}: must be"):
        ImageOptions(**{name: value})
    if name in IMAGE_NAMES:  # the sim parameter of the same name
        why = check_value(name, list(value) if isinstance(value, tuple) else value)
        assert why is not None and why.startswith(f"{name}: must be")
        with pytest.raises(ValueError, match=f"^{name}: must be"):
            sim_config_from({name: list(value) if isinstance(value, tuple) else value})


def test_sim_parameters_build_the_options_and_keep_them_on_change():
    names = {p.name for p in SCHEMA}
    assert IMAGE_NAMES <= names and IMAGE_NAMES <= RUNTIME
    assert {f.name for f in dataclasses.fields(ImageOptions)} == IMAGE_NAMES | {"texture_seed"}
    assert sim_config_from({}).image == ImageOptions()
    c = sim_config_from({"shading": 1, "occluder": "disc", "occluder_center": [300, 200], "seed": 5})
    assert c.image.shading == 1.0 and c.image.occluder == "disc" and c.image.occluder_center == (300.0, 200.0)
    assert c.image.texture_seed == 5 and sim_config_from({"seed": -1}).image.texture_seed is None
    # the node applies a change with sim_config_from({**cfg.__dict__, **changed}): the rest is kept
    d = sim_config_from({**c.__dict__, "light_angle": 30.0})
    assert d.image == dataclasses.replace(c.image, light_angle=30.0)


def test_random_combinations_render_through_either_camera():
    """Seeded random option sets (every option, valid ranges, occluders partly or wholly outside the
    image), pinhole and lens, random poses and speeds: an image, fractions in [0, 1], no exception."""
    rng = np.random.default_rng(17)
    lens = load_params(overrides={"camera.distortion": [-0.1, 0.02, 0.001, -0.001, 0.0]})
    for k, X in enumerate(random_poses(PARAMS, 16, rng)):
        image = ImageOptions(
            shading=float(rng.uniform(0, 1)), light_angle=float(rng.uniform(-90, 90)),
            background_texture=float(rng.choice([0.0, rng.uniform(0, 30)])),
            background_texture_scale=float(rng.uniform(0.5, 20)), background_gradient=float(rng.uniform(-80, 80)),
            background_gradient_angle=float(rng.uniform(-360, 360)),
            motion_blur_exposure=float(rng.choice([0.0, rng.uniform(0, 0.03)])),
            motion_blur_samples=int(rng.integers(2, 6)), lighting_drift_gain=float(rng.uniform(0, 0.9)),
            lighting_drift_offset=float(rng.uniform(-50, 50)), lighting_drift_period=float(rng.uniform(0.1, 100)),
            occluder=str(rng.choice(["none", "disc", "rect"])),
            occluder_center=(float(rng.uniform(-100, 740)), float(rng.uniform(-100, 580))),
            occluder_size=(float(rng.uniform(0.5, 300)), float(rng.uniform(0.5, 300))),
            occluder_angle=float(rng.uniform(-180, 180)), occluder_grey=float(rng.uniform(0, 255)),
            texture_seed=int(rng.integers(0, 1000)),
        )  # fmt: skip
        params = lens if k % 2 else PARAMS
        q = igm(params.robot, X)
        res = Renderer(params, RenderOptions(noise_sigma=float(rng.uniform(0, 5)), seed=k), image=image).render(
            q, X, float(rng.uniform(0, 10)), qdot=rng.uniform(-2, 2, 4)
        )
        assert res.image.shape == (480, 640) and res.image.dtype == np.uint8
        assert np.all((res.visible_fraction >= 0.0) & (res.visible_fraction <= 1.0 + 1e-9))
