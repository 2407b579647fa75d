"""The parameter loader: the packaged file, overrides, and every kind of bad input."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml

from par4_description.params import (
    ParamError,
    default_params_path,
    load_params,
    params_to_dict,
    rpy_to_matrix,
)


def raw_default() -> dict:
    return yaml.safe_load(default_params_path().read_text())


def write(tmp_path, raw) -> str:
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw) if not isinstance(raw, str) else raw)
    return str(path)


def test_default_file_values(params):
    r, c = params.robot, params.camera
    assert default_params_path().is_file()
    assert params.source == default_params_path().resolve()
    assert (r.motor_radius, r.arm_length, r.forearm_length) == (0.25, 0.30, 0.80)
    assert (r.parallelogram_width, r.leg_radius, r.nacelle_rod) == (0.10, 0.010, 0.10)
    assert np.allclose(np.degrees(r.alpha), [45, 135, 225, 315])
    assert np.allclose(r.b, [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]])
    assert np.array_equal(r.eps, [1, 1, 0, 0])
    assert np.allclose(c.K, [[1000, 0, 320], [0, 1000, 240], [0, 0, 1]])
    assert np.allclose(c.K @ c.K_inv, np.eye(3))
    assert np.allclose(c.cRb, np.eye(3)) and np.allclose(c.btc, [0, 0, -2.5]) and np.allclose(c.ctb, [0, 0, 2.5])
    assert np.allclose(params.start_pose, [0, 0, -0.9, 0])
    assert np.allclose(params.scenarios["general"], [0.1, -0.1, -0.85, math.radians(20)])
    assert np.allclose(params.scenarios["rotation"], [0, 0, -0.9, math.radians(20)])
    assert np.allclose(params.workspace.upper, [0.15, 0.15, -0.75, math.radians(30)])


def test_rpy_convention():
    # yaw 90 deg: x_c = y_b; roll 90 deg: y_c = z_b (extrinsic x then y then z: R = Rz Ry Rx).
    assert np.allclose(rpy_to_matrix([0, 0, math.pi / 2])[:, 0], [0, 1, 0])
    assert np.allclose(rpy_to_matrix([math.pi / 2, 0, 0])[:, 1], [0, 0, 1])
    r = rpy_to_matrix([0.3, -0.2, 0.7])
    assert np.allclose(r @ r.T, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)


def test_round_trip_through_dict(tmp_path, tilted_params):
    d = params_to_dict(tilted_params)
    again = load_params(write(tmp_path, d))
    assert again.robot == tilted_params.robot
    assert np.allclose(again.camera.bRc, tilted_params.camera.bRc)
    assert np.allclose(again.start_pose, tilted_params.start_pose)
    assert again.scenarios.keys() == tilted_params.scenarios.keys()


def test_overrides():
    p = load_params(overrides={"camera.fx": 900, "robot.leg_radius": 0.02, "scenarios.mine": [0, 0, -0.8, 10]})
    assert p.camera.K[0, 0] == 900.0 and p.robot.leg_radius == 0.02
    assert np.allclose(p.scenarios["mine"], [0, 0, -0.8, math.radians(10)])
    assert "general" in p.scenarios
    # the packaged defaults are untouched
    assert load_params().camera.fx == 1000.0


def _mutate(raw: dict, dotted: str, value) -> dict:
    raw = copy.deepcopy(raw)
    *parents, last = dotted.split(".")
    node = raw
    for k in parents:
        node = node[k]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return raw


_DELETE = object()

BAD_FILES = [
    ("robot.colour", "red", "robot.colour", "unknown key"),
    ("flavour", 1, "flavour", "unknown key"),
    ("camera.fx", _DELETE, "camera.fx", "missing"),
    ("robot", _DELETE, "robot", "missing"),
    ("robot.arm_length", 0.0, "robot.arm_length", "> 0"),
    ("robot.leg_radius", -0.01, "robot.leg_radius", "> 0"),
    ("camera.fy", -1000.0, "camera.fy", "> 0"),
    ("camera.width", 0, "camera.width", "> 0"),
    ("camera.fx", "abc", "camera.fx", "number"),
    ("camera.fx", True, "camera.fx", "number"),
    ("camera.width", 640.5, "camera.width", "integer"),
    ("robot", [1, 2], "robot", "mapping"),
    ("camera.position", [0.0, 0.0], "camera.position", "3 numbers"),
    ("start_pose", [0.0, 0.0, -0.9], "start_pose", "4 numbers"),
    ("scenarios.general", [0.1, -0.1, -0.85], "scenarios.general", "4 numbers"),
    ("joint_limits_deg", [10.0, -10.0], "joint_limits_deg", "min < max"),
    ("workspace.theta_deg", 30.0, "workspace.theta_deg", "list"),
    ("camera.cx", float("nan"), "camera.cx", "finite"),
    ("robot.kappa", float("inf"), "robot.kappa", "finite"),
    ("camera.rpy_deg", [0.0, float("nan"), 0.0], "camera.rpy_deg[1]", "finite"),
]


@pytest.mark.parametrize(("dotted", "value", "key", "words"), BAD_FILES)
def test_bad_file_names_the_key(tmp_path, dotted, value, key, words):
    path = write(tmp_path, _mutate(raw_default(), dotted, value))
    with pytest.raises(ParamError) as info:
        load_params(path)
    assert info.value.key == key
    assert str(info.value).startswith(key + ":")
    assert words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_nan_written_in_yaml(tmp_path):
    text = default_params_path().read_text().replace("fx: 1000.0", "fx: .nan")
    with pytest.raises(ParamError, match=r"^camera\.fx: must be finite"):
        load_params(write(tmp_path, text))


def test_malformed_yaml_names_the_file(tmp_path):
    path = write(tmp_path, "robot: [1, 2\ncamera: {")
    with pytest.raises(ParamError, match="malformed YAML") as info:
        load_params(path)
    assert info.value.key == path


def test_missing_file_names_the_file(tmp_path):
    path = str(tmp_path / "nope.yaml")
    with pytest.raises(ParamError, match="cannot read") as info:
        load_params(path)
    assert info.value.key == path


def test_top_level_not_a_mapping(tmp_path):
    with pytest.raises(ParamError, match="expected a mapping"):
        load_params(write(tmp_path, "- 1\n- 2\n"))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"camera.fxx": 1.0}, "camera.fxx"),
        ({"camera": 1.0}, "camera"),
        ({"robot.arm_length.x": 1.0}, "robot.arm_length.x"),
        ({"camera.fx": "900"}, "camera.fx"),
        ({"camera.fx": 0.0}, "camera.fx"),
        ({"camera.position": [1.0, 2.0]}, "camera.position"),
        ({"scenarios.mine.x": 1.0}, "scenarios.mine.x"),
    ],
)
def test_bad_overrides(overrides, key):
    with pytest.raises(ParamError) as info:
        load_params(overrides=overrides)
    assert info.value.key == key


def test_dataclasses_are_frozen(params):
    with pytest.raises(AttributeError):
        params.robot.arm_length = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        params.start_pose[0] = 1.0
    with pytest.raises(ValueError):
        params.camera.K[0, 0] = 1.0


def test_camera_distortion_is_optional_and_validated(tmp_path):
    from par4_description.params import ParamError, load_params, params_to_dict

    assert load_params().camera.distortion == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert not load_params().camera.has_distortion
    p = load_params(overrides={"camera.distortion": [-0.05, 0.01, 0.001, -0.002, 0.0]})
    assert p.camera.has_distortion and p.camera.D[0] == -0.05
    raw = params_to_dict(p)
    assert raw["camera"]["distortion"] == [-0.05, 0.01, 0.001, -0.002, 0.0]
    del raw["camera"]["distortion"]  # a file written before the key existed
    f = tmp_path / "old.yaml"
    f.write_text(yaml.safe_dump(raw))
    assert load_params(f).camera.distortion == (0.0,) * 5
    with pytest.raises(ParamError, match=r"^camera\.distortion"):
        load_params(overrides={"camera.distortion": [0.0, 0.0]})
    with pytest.raises(ParamError, match=r"^camera\.distortion\[1\]"):
        load_params(overrides={"camera.distortion": [0.0, float("nan"), 0.0, 0.0, 0.0]})
