"""The node's parameter schema (no ROS): defaults agree with the core, validation refuses bad values."""

from __future__ import annotations

import math

import pytest

from par4_description import load_params
from par4_description.params import ParamError
from par4_servo.config import ServoConfig
from par4_servo.node_params import SCHEMA, SCHEMA_BY_NAME, goal_pose_from_param, servo_config

PARAMS = load_params()
DEFAULTS = {s.name: s.default for s in SCHEMA}


def test_schema_defaults_are_the_core_defaults():
    cfg = servo_config(DEFAULTS, PARAMS)
    ref = ServoConfig(joint_limits=tuple(float(v) for v in PARAMS.joint_limits))
    assert cfg == ref
    assert DEFAULTS["watchdog_timeout"] == 0.05
    assert cfg.joint_limits == pytest.approx((math.radians(-20.0), math.radians(90.0)))


def test_every_entry_has_a_description_with_units_or_meaning():
    assert len({s.name for s in SCHEMA}) == len(SCHEMA)
    for s in SCHEMA:
        assert len(s.description) > 20, s.name
        value, err = s.problem(s.default)
        assert err is None, (s.name, err)


@pytest.mark.parametrize(("name", "value"), [
    ("feature_space", "metres"), ("interaction", "both"), ("gain", 0.0), ("gain", float("inf")), ("gain", True),
    ("gain", "1.0"), ("watchdog_timeout", -0.1), ("goal_pose", [0.0, 1.0]), ("goal_pose", [0.0, 0.0, float("nan"), 0]),
    ("joint_history", 0), ("joint_history", 2.5), ("adaptive_gain", 1), ("resume_factor", 0.5),
])
def test_bad_values_are_refused(name, value):
    _, err = SCHEMA_BY_NAME[name].problem(value)
    assert err


def test_values_that_only_fail_together():
    v = dict(DEFAULTS, cond_slowdown=1e5)  # above cond_halt
    with pytest.raises(ParamError, match="cond_slowdown"):
        servo_config(v, PARAMS)
    v = dict(DEFAULTS, watchdog_rate=10.0)  # period 0.1 s > watchdog_timeout 0.05 s
    with pytest.raises(ParamError, match="watchdog_rate"):
        servo_config(v, PARAMS)


def test_goal_pose_units():
    assert goal_pose_from_param([]) is None and goal_pose_from_param(None) is None
    assert goal_pose_from_param([0.1, -0.1, -0.85, 20]) == pytest.approx([0.1, -0.1, -0.85, math.radians(20.0)])
    value, err = SCHEMA_BY_NAME["gain"].problem(2)  # an integer is accepted as a number
    assert err is None and value == 2.0 and isinstance(value, float)
