"""One parameter file for every node; ROS parameters override single keys of it."""

import pytest
import rclpy
from rclpy.parameter import Parameter

from par4_description.params import ParamError, load_params
from par4_runtime.node_params import declare_model_parameters, flatten


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def node_with(context, *overrides: Parameter):
    return rclpy.create_node("par4_params_test", context=context, parameter_overrides=list(overrides))


def test_defaults_are_the_file(context):
    params = declare_model_parameters(node_with(context))
    nominal = load_params()
    assert params.camera.fx == nominal.camera.fx == 1000.0
    assert params.robot.forearm_length == 0.8


def test_ros_parameters_override_the_file(context):
    node = node_with(
        context, Parameter("camera.fx", value=900.0), Parameter("camera.position", value=[0.0, 0.0, -2.4])
    )
    params = declare_model_parameters(node)
    assert params.camera.fx == 900.0
    assert params.camera.btc.tolist() == [0.0, 0.0, -2.4]
    assert node.get_parameter("robot.leg_radius").value == 0.01  # every key is visible to `ros2 param`


def test_params_file_parameter_selects_another_file(context, tmp_path):
    text = load_params().source.read_text().replace("fx: 1000.0", "fx: 1234.0")
    other = tmp_path / "other.yaml"
    other.write_text(text)
    params = declare_model_parameters(node_with(context, Parameter("params_file", value=str(other))))
    assert params.camera.fx == 1234.0


@pytest.mark.parametrize(
    ("override", "key"),
    [(Parameter("robot.leg_radius", value=-1.0), "robot.leg_radius"), (Parameter("camera.fx", value=900), "camera.fx")],
)
def test_bad_override_names_the_key(context, override, key):
    with pytest.raises(ParamError, match=key):
        declare_model_parameters(node_with(context, override))


def test_flatten():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": 3}) == {"a.b": 1, "a.c.d": [1, 2], "e": 3}
