"""The simulator node's parameter schema (pure: no node is started)."""

import math

import numpy as np
import pytest

from par4_description import load_params
from par4_sim import node_params
from par4_sim.node_params import RUNTIME, SCHEMA, check_value, initial_pose, sim_config_from

PARAMS = load_params()


def test_defaults():
    c = sim_config_from({})
    assert c.mode == "realtime" and c.joint_state_rate == 500.0 and c.camera_rate == 100.0
    assert c.command_timeout == 0.1 and c.initial_pose is None and c.seed_or_none == 0
    np.testing.assert_array_equal(initial_pose(c, PARAMS), PARAMS.start_pose)


def test_every_parameter_has_a_description_with_its_meaning():
    names = [p.name for p in SCHEMA]
    assert len(names) == len(set(names))
    assert all(len(p.description) > 10 for p in SCHEMA)
    assert RUNTIME <= set(names)


def test_initial_pose_is_in_degrees_for_theta():
    c = sim_config_from({"initial_pose": [0.1, -0.1, -0.85, 20]})
    np.testing.assert_allclose(initial_pose(c, PARAMS), [0.1, -0.1, -0.85, math.radians(20.0)])
    c = sim_config_from({"initial_scenario": "general"})
    np.testing.assert_allclose(initial_pose(c, PARAMS), PARAMS.scenarios["general"])


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"mode": "fast"}, "mode"),
        ({"camera_rate": 0.0}, "camera_rate"),
        ({"camera_rate": 5000.0}, "camera_rate"),
        ({"joint_state_rate": -1.0}, "joint_state_rate"),
        ({"velocity_limit": math.nan}, "velocity_limit"),
        ({"command_timeout": 0.0}, "command_timeout"),
        ({"noise_sigma": -1.0}, "noise_sigma"),
        ({"initial_pose": [0.0, 0.0, -0.9]}, "initial_pose"),
        ({"initial_pose": [0.0, 0.0, "a", 0.0]}, "initial_pose"),
        ({"seed": -2}, "seed"),
        ({"distractor": 1}, "distractor"),
        ({"initial_pose": [0.0, 0.0, -0.9, 0.0], "initial_scenario": "general"}, "both"),
    ],
)
def test_invalid_values_are_refused_with_the_name(values, match):
    with pytest.raises(ValueError, match=match):
        sim_config_from(values)


def test_unknown_scenario_lists_the_known_ones():
    c = sim_config_from({"initial_scenario": "nowhere"})
    with pytest.raises(ValueError, match="general"):
        initial_pose(c, PARAMS)


def test_check_value_accepts_integers_for_doubles():
    assert check_value("camera_rate", 250) is None
    assert "camera_rate" in check_value("camera_rate", -250)


@pytest.mark.parametrize("camera", [1.0, 10.0, 33.3, 40.0, 50.0, 70.0, 100.0, 250.0, 300.0, 500.0, 2000.0])
def test_realtime_joint_state_rate_is_a_multiple_of_the_camera_rate_within_its_bounds(camera):
    rate = node_params.realtime_joint_state_rate(camera)
    n = rate / camera
    assert n == pytest.approx(round(n)) and round(n) >= 1
    if camera <= node_params.JOINT_STATE_RATE / 2:  # twice the camera rate at least, ten per watchdog period
        assert round(n) >= 2 and rate >= node_params.MIN_REALTIME_JOINT_STATE_RATE - 1e-9
        assert rate - camera < max(2 * camera, node_params.MIN_REALTIME_JOINT_STATE_RATE)  # the smallest such
    if camera <= node_params.JOINT_STATE_RATE:  # never above the node's default unless the camera is
        assert rate <= node_params.JOINT_STATE_RATE + 1e-9


@pytest.mark.parametrize("bad", [0.0, -50.0, float("nan"), float("inf")])
def test_realtime_joint_state_rate_refuses_a_bad_camera_rate(bad):
    with pytest.raises(ValueError, match="camera rate"):
        node_params.realtime_joint_state_rate(bad)
