"""The batched leg geometry (par4_description.measured) against the plain functions it stands for.

arm_terms = (l x_p, y_p from arm_frames, A_i1 = arm_ends - (H/2) z_p in F_c); measured_legs =
(leg_direction_from_edges, x_e_from_measurements, and the closure |A_i1 B_i1 - L u_i| with
A_i1, B_i1 from leg_ends at the measured nacelle), on the default file, a tilted camera and three
drawn per-leg geometries, at random poses with noisy edges and with a lost edge on legs 2 and 3.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from par4_description import geometry as g
from par4_description import interaction as it
from par4_description import lines
from par4_description.camera import CameraModel
from par4_description.measured import arm_terms, measured_legs


@pytest.fixture(params=["default", "tilted", "perleg0", "perleg1", "perleg2"])
def any_params(request, params, tilted_params, perleg_worlds):
    if request.param.startswith("perleg"):
        return perleg_worlds[int(request.param[-1])]
    return params if request.param == "default" else tilted_params


def _plain(p, q, n_c, measured):
    """The same quantities from the plain functions: -> (A_c, y_b, u_c, u_b, x_e, C4, C1, closure)."""
    r, cam = p.robot, p.camera
    x_p, y_p, z_p = g.arm_frames(r, q)
    A_c = (g.arm_ends(r, q) - 0.5 * r.parallelogram_widths[:, None] * z_p) @ cam.cRb.T + cam.ctb
    n = np.where(measured[:, None, None], n_c, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    u_c = lines.leg_direction_from_edges(n)
    u_b = u_c @ cam.cRb
    x_e, C4, C1 = it.x_e_from_measurements(r, q, u_b)
    A, B = g.leg_ends(r, q, np.array([*C4, math.atan2(x_e[1], x_e[0])]))
    d = B[:, 0] - A[:, 0]
    length = np.linalg.norm(d, axis=1)
    closure = np.where(measured, np.linalg.norm(d - r.forearm_lengths[:, None] * u_b, axis=1),
                       np.abs(length - r.forearm_lengths))
    u_b = np.where(measured[:, None], u_b, d / length[:, None])
    return A_c, y_p, u_b @ cam.cRb.T, u_b, x_e, C4, C1, closure


@pytest.mark.parametrize("lost", [(), (1,), (1, 2)])
def test_batched_equals_plain(any_params, lost):
    p = any_params
    cam = CameraModel(p.camera)
    rng = np.random.default_rng(5)
    measured = np.ones(4, dtype=bool)
    measured[list(lost)] = False
    for X in g.random_poses(p, 20, rng, min_axis_distance=0.05):
        me = lines.model_edges(p, None, X, cam)
        n_c = me.n_c + 1e-4 * rng.normal(size=(4, 2, 3))
        n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
        n_c[~measured, 1] = 0.0  # a lost edge's normal is not looked at
        arms = arm_terms(p, me.q)
        legs = measured_legs(p, arms, n_c, None if not lost else measured)
        A_c, y_b, u_c, u_b, x_e, C4, C1, closure = _plain(p, me.q, n_c, measured)
        for name, a, b in (("A_c", arms.A_c, A_c), ("y_b", arms.y_b, y_b), ("u_c", legs.u_c, u_c),
                           ("u_b", legs.u_b, u_b), ("x_e", legs.x_e, x_e), ("C4", legs.C4, C4),
                           ("C1", legs.C1, C1)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13, err_msg=name)
        np.testing.assert_allclose(arms.l_x_b, p.robot.arm_lengths[:, None] * g.arm_frames(p.robot, me.q)[0],
                                   rtol=0, atol=1e-15)
        np.testing.assert_allclose(legs.closure, closure, rtol=1e-9, atol=1e-13)  # [m]
        assert (legs.measured == measured).all()


def test_parallel_edges_give_no_direction(params):
    me = lines.model_edges(params, None, params.start_pose)
    n_c = me.n_c.copy()
    n_c[2] = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    with np.errstate(all="ignore"):
        legs = measured_legs(params, arm_terms(params, me.q), n_c)
    assert not np.isfinite(legs.u_c[2]).any() and np.isfinite(legs.u_c[[0, 1, 3]]).all()
