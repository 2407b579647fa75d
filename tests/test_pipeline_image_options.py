"""The in-process pipeline renders with the sim node's harder-image parameters, as the node does."""

import numpy as np

from par4_bringup.pipeline import Pipeline, PipelineConfig, model_goal
from par4_description import load_params
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer

MODEL = load_params()
GENERAL = np.asarray(MODEL.scenarios["general"], dtype=float)


def test_the_pipeline_takes_the_sim_image_parameters():
    sim = {"shading": 0.5, "occluder": "disc", "occluder_center": [250.0, 150.0], "motion_blur_exposure": 0.004}
    p = Pipeline(MODEL, MODEL.start_pose, model_goal(MODEL, GENERAL), config=PipelineConfig(sim=sim))
    expected = ImageOptions(shading=0.5, occluder="disc", occluder_center=(250.0, 150.0), motion_blur_exposure=0.004)
    assert p.renderer.image == expected
    frames = []
    p.renderer.render = lambda *a, **k: frames.append(k) or Renderer.render(p.renderer, *a, **k)
    p.frame()
    assert "qdot" in frames[0] and np.array_equal(frames[0]["qdot"], p.sim.qdot)
