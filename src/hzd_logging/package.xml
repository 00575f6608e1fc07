<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hzd_logging</name>
  <version>0.1.0</version>
  <description>MCAP recording in rosbag2 layout, replay and analysis plots</description>
  <maintainer email="dev@hzd-stack.invalid">HZD stack developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>hzd_core</exec_depend>
  <exec_depend>hzd_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- mcap_ros2; its pip package brings mcap and zstandard, which have no rosdep key of their own -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- foxglove-sdk (the Foxglove WebSocket server) has no rosdep key: ros2_ws/requirements.txt installs it -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <!-- the bags are read back with rosbags, a reader that is not ours -->
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>std_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
