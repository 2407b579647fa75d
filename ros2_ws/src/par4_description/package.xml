<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>par4_description</name>
  <version>0.1.0</version>
  <description>Par4 robot and camera model: parameters, geometry (IGM, FGM, D_inv), leg-edge interaction matrices, frame and topic names (numpy, no ROS: the shared ROS runtime is par4_runtime).</description>
  <maintainer email="par4-maintainers@example.org">Par4 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-opencv</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
