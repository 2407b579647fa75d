"""The launch file's parameter YAML names only parameters the nodes declare (launch is not on PyPI)."""

import ast
from pathlib import Path

import yaml

from par4_bag import recorder_params
from par4_description.params import default_params_path
from par4_runtime.node_params import flatten
from par4_runtime.ros_main import REALTIME_PRIORITY
from par4_servo import node_params as servo_params
from par4_sim import node_params as sim_params
from par4_vision import node_params as vision_params

BRINGUP = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "par4_bringup"
MODEL_KEYS = {"params_file", *flatten(yaml.safe_load(default_params_path().read_text()))}
DECLARED = {
    "sim_node": {s.name for s in sim_params.SCHEMA} | {REALTIME_PRIORITY},
    "vision_node": {s.name for s in vision_params.all_specs()} | {REALTIME_PRIORITY},
    "servo_node": {s.name for s in servo_params.SCHEMA} | {REALTIME_PRIORITY},
    "recorder_node": {s.name for s in recorder_params.SCHEMA},
}


def test_every_yaml_parameter_is_declared_by_its_node():
    config = yaml.safe_load((BRINGUP / "par4_bringup" / "config" / "par4_nodes.yaml").read_text())
    assert set(config) == set(DECLARED)
    for node, section in config.items():
        unknown = set(section["ros__parameters"]) - DECLARED[node] - MODEL_KEYS
        assert not unknown, f"{node}: {sorted(unknown)}"


def test_launch_file_starts_the_four_nodes_under_the_yaml_names():
    tree = ast.parse((BRINGUP / "launch" / "par4_demo.launch.py").read_text())
    names = {
        kw.value.value
        for call in ast.walk(tree)
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "Node"
        for kw in call.keywords
        if kw.arg == "name"
    }
    assert names == set(DECLARED)
