<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 MCAP bags for softarm: a crash-safe writer, reader, recovery, info, the recorder node and playback.</description>
  <maintainer email="softarm@example.com">softarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>softarm_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
