#!/bin/bash
# Source ROS 2 Jazzy and the Par4 workspace, then run the command (default: the demo).
set -e
source /opt/ros/jazzy/setup.bash
source /par4/ros2_ws/install/setup.bash
exec "$@"
