<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>par4_bringup</name>
  <version>0.1.0</version>
  <description>Par4 bring-up: the par4 command, the demo launcher, offline re-processing and the ROS launch file.</description>
  <maintainer email="par4-maintainers@example.org">Par4 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- pip-only (no rosdep key; see the README): foxglove-sdk (PyPI foxglove-sdk: the live view's Foxglove WebSocket server) -->
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>par4_interfaces</exec_depend>
  <exec_depend>par4_description</exec_depend>
  <exec_depend>par4_runtime</exec_depend>
  <exec_depend>par4_sim</exec_depend>
  <exec_depend>par4_vision</exec_depend>
  <exec_depend>par4_servo</exec_depend>
  <exec_depend>par4_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- std_srvs: the servo's capture_goal, for teaching a goal in par4 demo (option teach) -->
  <exec_depend>std_srvs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <exec_depend>python3-websockets</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
