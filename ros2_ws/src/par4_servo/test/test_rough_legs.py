"""A taught goal's leg 2 or 3 with a rough edge fit is left out of s* (par4_servo.goal.rough_legs)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.params import ParamError
from par4_servo.config import ServoConfig
from par4_servo.goal import GoalError, goal_from_edges
from par4_servo.node_params import SCHEMA, servo_config

PARAMS = load_params()
ALL = np.ones((4, 2), dtype=bool)
ME = model_edges(PARAMS, None, PARAMS.scenarios["general"])
COUNT = np.full((4, 2), 50.0)


def _residual(leg: int, edge: int, value: float) -> np.ndarray:
    r = np.full((4, 2), 0.03)  # the noise-free renders' typical RMS residual [px]
    r[leg - 1, edge - 1] = value
    return r


def _goal(residual: np.ndarray, ratio: float = 20.0):
    return goal_from_edges(PARAMS, ME.n_c, ME.n_p, ALL, q=ME.q, residual=residual, num_samples=COUNT,
                           max_spread_ratio=ratio)


def test_a_rough_leg_2_or_3_is_left_out_with_both_edges():
    for leg in (2, 3):
        g = _goal(_residual(leg, 2, 0.03 * 30))  # 30 x the others' residual: 30 x their normal spread
        expected = ALL.copy()
        expected[leg - 1] = False
        assert (g.edges.valid == expected).all()
        assert not g.edges.n_c[leg - 1].any() and not g.edges.n_p[leg - 1].any()
        assert f"leg {leg}" in g.left_out
        assert g.L_camera is not None  # the desired interaction of the other six edges


def test_below_the_ratio_nothing_is_left_out():
    g = _goal(_residual(2, 2, 0.03 * 15))
    assert g.edges.valid.all() and g.left_out == ""


def test_legs_1_and_4_are_never_left_out():
    for leg in (1, 4):
        g = _goal(_residual(leg, 1, 3.0))
        assert g.edges.valid.all() and g.left_out == ""


def test_off_or_without_residuals_the_goal_is_unchanged():
    rough = _residual(2, 2, 3.0)
    for g in (_goal(rough, ratio=0.0),
              goal_from_edges(PARAMS, ME.n_c, ME.n_p, ALL, q=ME.q, max_spread_ratio=20.0)):
        assert g.edges.valid.all() and g.left_out == ""
        plain = goal_from_edges(PARAMS, ME.n_c, ME.n_p, ALL, q=ME.q)
        assert np.array_equal(g.edges.n_c, plain.edges.n_c)


def test_the_remaining_edges_are_still_checked():
    flipped_leg1 = ME.n_c.copy(), ME.n_p.copy()
    flipped_leg1[0][0], flipped_leg1[1][0] = -ME.n_c[0], -ME.n_p[0]
    with pytest.raises(GoalError, match="wrong side"):
        goal_from_edges(PARAMS, *flipped_leg1, ALL, q=ME.q, residual=_residual(2, 2, 3.0), num_samples=COUNT,
                        max_spread_ratio=20.0)


def test_the_parameter_reaches_the_config_and_is_bounded():
    values = {p.name: p.default for p in SCHEMA}
    assert servo_config(values, PARAMS).goal_max_spread_ratio == 0.0
    values["goal_max_spread_ratio"] = 20.0
    assert servo_config(values, PARAMS).goal_max_spread_ratio == 20.0
    with pytest.raises(ParamError, match="goal_max_spread_ratio"):
        ServoConfig(goal_max_spread_ratio=-1.0)
