<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>par4_bag</name>
  <version>0.1.0</version>
  <description>Par4 MCAP recording, replay, bag info and reports (rosbag2-compatible bags).</description>
  <maintainer email="par4-maintainers@example.org">Par4 maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- pip-only (no rosdep key; see the README): mcap (PyPI mcap: the MCAP records), mcap-ros2-support (PyPI mcap-ros2-support: decodes a bag by its own schema when it differs from the installed type), zstandard (PyPI zstandard: chunk compression), lz4 (PyPI lz4: the optional lz4 chunk compression, installed with mcap); tests: rosbags (PyPI rosbags: a peer bag reader) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- recorded by default (par4_topics): their types are loaded by name -->
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>par4_interfaces</exec_depend>
  <exec_depend>par4_description</exec_depend>
  <exec_depend>par4_runtime</exec_depend>
  <exec_depend>par4_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
