"""``tracker.rim_slope``: the rim level follows a leg's shading only where the leg rises from its
silhouette (kernels._shading_slope), never on the renderer's plain legs and their flat rim."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description.geometry import fgm, igm
from par4_description.params import load_params
from par4_description.world import draw_world
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer, RenderOptions
from par4_sim.scene import Appearance
from par4_sim.simulation import SimConfig, Simulation
from par4_vision.config import TrackerConfig
from par4_vision.prediction import PosePredictor, predict_from_joints
from par4_vision.tracker import Tracker

# Model joint angles [deg] of three of test_calibrate_cli's configurations (`par4 world --seed 2`,
# 14 D-optimal with --k1): legs seen against an arm or a plate, whose edge contrast (72-87 grey
# levels) makes the rise after the flat rim exceed SLOPE_ONSET of it; the onset alone moved edge 2
# of leg 4 of the second by 0.04 px outwards, that of the third by 0.012 px.
WORLD2_CONFIGS_DEG = ([37.4685, 37.4685, 43.3113, 43.3113], [10.5584, 19.7677, 27.3821, 10.599],
                      [34.1666, 56.8144, 56.1139, 35.1786])  # fmt: skip


def _trackers(params, **kw) -> dict[bool, Tracker]:
    cam = params.camera
    return {on: Tracker(cam.K, cam.width, cam.height, TrackerConfig(rim_slope=on, **kw)) for on in (False, True)}


def _line_gap(a: np.ndarray, b: np.ndarray, segment: np.ndarray) -> float:
    """Largest distance between pixel lines a and b (3,) over a segment (2, 2) [px]."""
    pts = np.linspace(segment[0], segment[1], 11)
    ua, ub = a / np.hypot(*a[:2]), b / np.hypot(*b[:2])
    ub = ub if ua[:2] @ ub[:2] > 0.0 else -ub
    return float(np.max(np.abs((pts @ ua[:2] + ua[2]) - (pts @ ub[:2] + ub[2]))))


def test_plain_renders_of_a_drawn_world_are_unchanged():
    """The renders where the shading onset alone acted: the same lines to 1e-3 px."""
    model = load_params()
    world = draw_world(load_params(), 2)
    predictor = PosePredictor(model)
    worst, edges = 0.0, 0
    for q_deg in WORLD2_CONFIGS_DEG:
        q_read = model.encoders_from_joints(np.radians(q_deg))
        X = fgm(world.robot, world.joints_from_encoders(q_read), world.start_pose)
        sim = Simulation(world, X, SimConfig())
        image = Renderer(world, RenderOptions()).render(sim.q, sim.X).image
        pred = predictor.predict(model.joints_from_encoders(sim.measured_q()))
        out = {}
        for on, trk in _trackers(model, max_arm_error=1.0, max_closure_error=1.0).items():
            for _ in range(3):
                out[on] = trk.track(image, pred)
        both = out[False].valid & out[True].valid
        for i, j in np.argwhere(both):
            worst = max(worst, _line_gap(out[False].normal_pixel[i, j], out[True].normal_pixel[i, j],
                                         out[False].segments[i, j]))
            edges += 1
    assert edges >= 20
    assert worst < 1e-3, worst


@pytest.mark.parametrize("shaded", ["no flat rim", "lambert"])
def test_shaded_legs_come_outwards(shaded):
    """Legs shaded from their silhouettes (sigma 2): the inward bias of the flat rim level at least
    a third smaller, the line error lower (docs/results.md, "Edge locator under blur and shading")."""
    params = load_params()
    appearance = Appearance(rim=0.0, leg_edge=120.0, leg_amp=100.0) if shaded == "no flat rim" else None
    image = ImageOptions(shading=0.6) if shaded == "lambert" else None
    renderer = Renderer(params, RenderOptions(noise_sigma=2.0, seed=5), appearance, image)
    offset = {False: [], True: []}
    for X in np.array([[0.02, -0.05, -0.85, 0.2], [-0.06, 0.04, -0.9, -0.3], [0.08, 0.07, -0.8, 0.1]]):
        q = igm(params.robot, X)
        pred = predict_from_joints(params, q)
        frames = [renderer.render(q, X) for _ in range(3)]
        for on, trk in _trackers(params).items():
            for f in frames:
                es = trk.track(f.image, pred)
            for i, j in np.argwhere(es.valid & f.visible):
                line = es.normal_pixel[i, j] / np.hypot(*es.normal_pixel[i, j, :2])
                pts = np.linspace(f.segments[i, j, 0], f.segments[i, j, 1], 11)
                offset[on].append(-float(np.mean(pts @ line[:2] + line[2])))  # outward +
    flat, sloped = np.mean(offset[False]), np.mean(offset[True])
    assert len(offset[True]) >= 16
    assert flat < -0.15, flat
    assert abs(sloped) < 0.67 * abs(flat), (flat, sloped)
