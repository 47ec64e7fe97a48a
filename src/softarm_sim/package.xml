<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_sim</name>
  <version>0.1.0</version>
  <description>The simulated softarm: arm model, fake hardware node, fake Modbus valve board.</description>
  <maintainer email="softarm@example.com">softarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>softarm_common</exec_depend>
  <exec_depend>softarm_driver</exec_depend>
  <exec_depend>softarm_mocap</exec_depend>
  <exec_depend>softarm_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pymodbus</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
