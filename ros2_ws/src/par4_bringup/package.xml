<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>par4_bringup</name>
  <version>0.1.0</version>
  <description>Par4 bring-up: the par4 command, the demo launcher and the ROS launch file.</description>
  <maintainer email="par4-maintainers@example.org">Par4 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>par4_description</exec_depend>
  <exec_depend>par4_sim</exec_depend>
  <exec_depend>par4_vision</exec_depend>
  <exec_depend>par4_servo</exec_depend>
  <exec_depend>par4_bag</exec_depend>
  <exec_depend>std_srvs</exec_depend>  <!-- par4 demo --teach: the servo's capture_goal -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
