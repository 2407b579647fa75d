"""Sim, vision, servo and recorder on a real ROS 2 Jazzy install (`ros2 launch par4_bringup par4_demo.launch.py`).

The same set as `par4 demo`, without its progress display and report. Arguments: mode
(lockstep|realtime), camera_rate [Hz], noise [grey levels], bag (output folder), rt_priority
(SCHED_FIFO priority of sim and vision, 0 = normal scheduling; the servo runs 10 above them, at
most 99, as `par4 demo --mode realtime` runs it: its watchdog timer preempts them). In realtime the
sim publishes joint states at par4_sim.node_params.realtime_joint_state_rate(camera_rate), as
`par4 demo` does. Node parameters,
among them the goal (`servo_node.goal_pose`, the seed's general scenario): config/par4_nodes.yaml,
then config/par4_nodes_<mode>.yaml, the two files `par4 demo` starts from too
(par4_bringup.node_config); robot and camera: par4_description's par4.yaml. Not run in this
project's CI (no launch on PyPI).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from par4_sim.node_params import realtime_joint_state_rate


def _sim_node(context, files, loop_rt):
    """The sim with the mode, rate and noise asked; in realtime its joint states at the rate for that camera rate."""
    mode = LaunchConfiguration("mode").perform(context)
    rate = float(LaunchConfiguration("camera_rate").perform(context))
    run = {"mode": mode, "camera_rate": rate, "noise_sigma": float(LaunchConfiguration("noise").perform(context))}
    if mode == "realtime":
        run["joint_state_rate"] = realtime_joint_state_rate(rate)
    return [Node(package="par4_sim", executable="sim_node", name="sim_node", output="screen",
                 parameters=[*files, loop_rt, run])]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("par4_bringup")
    nodes_yaml = os.path.join(share, "config", "par4_nodes.yaml")
    fastdds = os.path.join(get_package_share_directory("par4_runtime"), "config", "fastdds.xml")
    mode = LaunchConfiguration("mode")
    # what the mode needs (lockstep: the other nodes on the simulator's /clock, the servo's watchdog)
    mode_yaml = PathJoinSubstitution([share, "config", ["par4_nodes_", mode, ".yaml"]])
    files = [nodes_yaml, mode_yaml]
    rt = LaunchConfiguration("rt_priority")
    loop_rt = {"realtime_priority": ParameterValue(rt, value_type=int)}
    # par4_bringup.demo_args.servo_rt_priority: the servo above the sim and the vision
    servo_rt = {"realtime_priority": ParameterValue(
        PythonExpression(["min(99, ", rt, " + 10) if ", rt, " > 0 else 0"]), value_type=int)}
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="lockstep"),
        DeclareLaunchArgument("camera_rate", default_value="250.0"),
        DeclareLaunchArgument("noise", default_value="0.0"),
        DeclareLaunchArgument("bag", default_value="par4_bag"),
        DeclareLaunchArgument("rt_priority", default_value="0"),
        # Large shared-memory segment: the default one holds about one image (see README).
        SetEnvironmentVariable("FASTDDS_DEFAULT_PROFILES_FILE", fastdds),
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", fastdds),
        Node(package="par4_bag", executable="recorder_node", name="recorder_node", output="screen",
             parameters=[*files, {"output_dir": LaunchConfiguration("bag")}]),
        Node(package="par4_servo", executable="servo_node", name="servo_node", output="screen",
             parameters=[*files, servo_rt]),
        Node(package="par4_vision", executable="vision_node", name="vision_node", output="screen",
             parameters=[*files, loop_rt]),
        OpaqueFunction(function=_sim_node, args=[files, loop_rt]),
    ])  # fmt: skip
