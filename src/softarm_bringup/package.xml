<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_bringup</name>
  <version>0.1.0</version>
  <description>Starting the softarm node sets: a supervisor driven by YAML configurations, ROS 2 launch files, trajectory tracking through ROS, and the end-to-end demo.</description>
  <maintainer email="softarm@example.com">softarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>softarm_bag</exec_depend>
  <exec_depend>softarm_common</exec_depend>
  <exec_depend>softarm_driver</exec_depend>
  <exec_depend>softarm_ik</exec_depend>
  <exec_depend>softarm_mocap</exec_depend>
  <exec_depend>softarm_msgs</exec_depend>
  <exec_depend>softarm_sim</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
