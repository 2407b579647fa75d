"""The launch file's parameter YAML names only parameters the nodes declare (launch is not on PyPI)."""

import ast
from pathlib import Path

import numpy as np
import pytest
import yaml

from par4_bag import recorder_params
from par4_description.params import default_params_path, load_params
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


@pytest.mark.parametrize("name", ["par4_nodes.yaml", "par4_nodes_lockstep.yaml", "par4_nodes_realtime.yaml"])
def test_every_yaml_parameter_is_declared_by_its_node(name):
    config = yaml.safe_load((BRINGUP / "par4_bringup" / "config" / name).read_text())
    assert set(config) == set(DECLARED)
    for node, section in config.items():
        unknown = set(section["ros__parameters"]) - DECLARED[node] - MODEL_KEYS - {"use_sim_time"}
        assert not unknown, f"{node}: {sorted(unknown)}"


# What `par4 demo` sets on top of the files, from its options (par4_bringup.demo.node_parameters).
DEMO_OPTIONS = {
    "sim": {"camera_rate", "initial_pose", "noise_sigma", "min_status_subscribers", "joint_state_rate",
            REALTIME_PRIORITY},
    "vision": {REALTIME_PRIORITY},
    "servo": {"goal_pose", "goal_edges_file", "feature_space", REALTIME_PRIORITY},
    "recorder": {"output_dir", "topics", "custom_data", "image_every"},
}


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_demo_starts_from_the_launch_files_parameters(mode):
    """Every parameter of the launch file's two files reaches the demo's nodes unchanged unless it is
    one of the demo's options; the mode's settings (watchdog, clock, image age) are the files'."""
    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_bringup.node_config import load_node_parameters

    files = load_node_parameters(mode)
    params, pose = load_params(), np.array([0.0, 0.0, -0.9, 0.0])
    demo = node_parameters(DemoConfig(mode=mode), params, pose, pose, Path("bag"))
    for node, values in files.items():
        extra = set(demo[node]) - set(values) - DEMO_OPTIONS[node]
        assert not extra, f"{node}: the demo sets {sorted(extra)} the files do not"
        for key, value in values.items():
            if key not in DEMO_OPTIONS[node]:
                assert demo[node][key] == value, (node, key)
    servo = demo["servo"]
    assert servo["watchdog_timeout"] == (0.5 if mode == "lockstep" else 0.05)
    assert servo["edge_clock"] == ("joints" if mode == "lockstep" else "ros")
    assert demo["vision"]["max_image_age"] == (0.0 if mode == "lockstep" else 0.03)
    assert demo["sim"]["mode"] == mode
    if mode == "lockstep":  # the demo's monitor is one more servo/status subscriber
        assert demo["sim"]["min_status_subscribers"] == files["sim"]["min_status_subscribers"] + 1
        assert "joint_state_rate" not in demo["sim"]  # the node's 500 Hz per simulated second
    else:
        assert demo["sim"]["joint_state_rate"] == sim_params.realtime_joint_state_rate(demo["sim"]["camera_rate"])
    taught = node_parameters(DemoConfig(mode=mode), params, pose, pose, Path("bag"), goal_file=Path("g.yaml"))
    assert "goal_pose" not in taught["servo"] and taught["servo"]["goal_edges_file"] == "g.yaml"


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
