<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>modular_vtol_allocator</name>
  <version>0.1.0</version>
  <description>Constrained control allocation (FA-CCAP, VT-CCAP), the pose controller and the MAVLink bridge, as libraries and ROS 2 nodes.</description>
  <maintainer email="dev@modular-vtol.org">modular-vtol developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>modular_vtol_model</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- From PyPI (no rosdep key on Jazzy): pymavlink; see requirements.txt -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
