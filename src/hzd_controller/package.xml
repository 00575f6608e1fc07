<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hzd_controller</name>
  <version>0.1.0</version>
  <description>1 kHz HZD controller</description>
  <maintainer email="dev@hzd-stack.invalid">HZD stack developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>hzd_core</exec_depend>
  <exec_depend>hzd_ros</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>hzd_interfaces</exec_depend>
  <!-- hzd_planner.conversions: hzd_interfaces/Gait -> hzd_core Gait for controller/gait -->
  <exec_depend>hzd_planner</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <!-- the tests drive AMBER-3M's simulated board; the node itself loads hardware by name (hzd_hardware entry
       points: the gait's robot's own plugin unless hardware:= names one), from whichever driver is installed -->
  <test_depend>amber_driver</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>lifecycle_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
