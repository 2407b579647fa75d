"""A taught goal's closure check allows the model's error in a world unlike the model, and no more
(par4_bringup.teach_checks)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_bringup.teach_checks import BASE_CLOSURE, taught_closure_limit, world_closure
from par4_description.camera import CameraModel
from par4_description.geometry import igm
from par4_description.lines import edge_normals, leg_axes, model_edges
from par4_description.params import load_params
from par4_description.world import WorldMagnitudes, draw_world
from par4_servo.goal import GoalError, goal_from_edges

MODEL = load_params()
GOAL = np.asarray(MODEL.scenarios["general"], dtype=float)
ALL = np.ones((4, 2), dtype=bool)


def test_the_allowance_is_the_models_error_at_the_goal():
    limit = taught_closure_limit(MODEL, GOAL)
    assert limit.sigma.shape == (4,) and np.all(limit.sigma[:3] > 0.0)
    assert limit.sigma[3] == 0.0  # C4 is placed at leg 4's ball joint: its chain closes by construction
    assert BASE_CLOSURE < limit.limit <= MODEL.hardware_limits.max_closure_error
    assert limit.limit == pytest.approx(max(BASE_CLOSURE, 3.0 * limit.sigma.max()))
    # a model stated closer to the robot is allowed less; an exact one the calibrated model's limit
    tighter = taught_closure_limit(MODEL, GOAL, WorldMagnitudes(length=0.001, point=0.001, axis_angle_deg=0.1,
                                                                joint_offset_deg=0.1, camera_angle_deg=0.2,
                                                                camera_position=0.002))
    assert np.allclose(tighter.sigma, limit.sigma / 5.0, rtol=0.05)
    assert tighter.limit == pytest.approx(BASE_CLOSURE) and BASE_CLOSURE < limit.limit
    zero = WorldMagnitudes(length=0.0, point=0.0, axis_angle_deg=0.0, joint_offset_deg=0.0, camera_angle_deg=0.0,
                           camera_position=0.0)
    assert taught_closure_limit(MODEL, GOAL, zero).limit == pytest.approx(BASE_CLOSURE)
    # the linearised spread agrees with the closures of drawn worlds (exact edges, the same goal)
    drawn = [np.linalg.norm(world_closure(draw_world(MODEL, s, WorldMagnitudes(k1=0.0)), MODEL, GOAL), axis=1)
             for s in range(1, 21)]
    rms = np.sqrt(np.mean(np.square(drawn), axis=0))
    assert np.allclose(rms, limit.sigma, rtol=0.2, atol=1e-9), (rms, limit.sigma)


def test_world_18s_taught_goal_passes_where_the_fixed_limit_refuses_it():
    """World 18 of the robustness study (k1 = 0): the world's exact edges at the general goal, read
    by the model, miss closing by 31 mm, over the calibrated model's 30 mm."""
    world = draw_world(MODEL, 18, WorldMagnitudes(k1=0.0))
    q = igm(world.robot, GOAL)
    n_p = model_edges(world, q, GOAL, CameraModel(world.camera)).n_p
    n_c = CameraModel(MODEL.camera).camera_line_from_pixel(n_p)
    q_model = MODEL.joints_from_encoders(world.encoders_from_joints(q))
    with pytest.raises(GoalError, match="closure error 31"):
        goal_from_edges(MODEL, n_c, n_p, ALL, q=q_model)
    limit = taught_closure_limit(MODEL, GOAL)
    assert goal_from_edges(MODEL, n_c, n_p, ALL, q=q_model, max_closure=limit.limit).q is not None


@pytest.mark.parametrize("bias, refused", [(0.025, False), (0.05, True)])
def test_a_leg_direction_50_mm_off_is_still_refused(bias, refused):
    """The model's own edges at the goal with leg 2 turned so that its ball joint misses by ``bias``."""
    q = igm(MODEL.robot, GOAL)
    A_c, u_c = leg_axes(MODEL, q, GOAL)
    L = MODEL.robot.forearm_lengths[1]
    side = np.cross(u_c[1], A_c[1])
    side /= np.linalg.norm(side)
    turned = L * u_c[1] + bias * side
    u_c = u_c.copy()
    u_c[1] = turned / np.linalg.norm(turned)
    n_c = edge_normals(A_c, u_c, MODEL.robot.leg_radius)
    n_p = CameraModel(MODEL.camera).pixel_line_from_camera(n_c)
    limit = taught_closure_limit(MODEL, GOAL).limit
    if refused:
        assert limit < bias * 0.995
        with pytest.raises(GoalError, match="closure error"):
            goal_from_edges(MODEL, n_c, n_p, ALL, q=q, max_closure=limit)
    else:
        assert goal_from_edges(MODEL, n_c, n_p, ALL, q=q, max_closure=limit).q is not None
