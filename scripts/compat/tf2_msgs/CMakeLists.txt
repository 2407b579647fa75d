# tf2_msgs/msg/TFMessage for a venv without ROS 2's geometry2 (no wheel of it exists): the same
# type (name, fields, so the same RIHS01 hash) as Jazzy's tf2_msgs, which a real install already
# has. Built by scripts/setup.sh only when `import tf2_msgs` fails; never part of ros2_ws.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)
find_package(ament_cmake REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
