<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hzd_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the whole stack as separate processes (there is no ros2 launch on PyPI): the demo and the end-to-end runs</description>
  <maintainer email="dev@hzd-stack.invalid">HZD stack developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>hzd_core</exec_depend>
  <exec_depend>hzd_ros</exec_depend>
  <exec_depend>hzd_interfaces</exec_depend>
  <exec_depend>hzd_planner</exec_depend>
  <exec_depend>hzd_controller</exec_depend>
  <exec_depend>hzd_logging</exec_depend>
  <exec_depend>amber_driver</exec_depend>
  <exec_depend>atalante_driver</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <!-- hzd-launch: finds the launch files in the package share and reads them -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
