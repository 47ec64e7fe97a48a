<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_mocap</name>
  <version>0.1.0</version>
  <description>NOKOV XINGYING motion capture over VRPN: the tip pose in the arm base frame, a VRPN server for tests, and a TRC importer.</description>
  <maintainer email="softarm@example.com">softarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>softarm_common</exec_depend>
  <exec_depend>softarm_bag</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
