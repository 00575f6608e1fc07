<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hzd_core</name>
  <version>0.1.0</version>
  <description>ROS-free core of the HZD walking stack: robot models, dynamics, hybrid system, saltation, Bezier outputs, gait NLP, simulation, control law</description>
  <maintainer email="dev@hzd-stack.invalid">HZD stack developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- the compiled tick (native/) is built at first use and links zlib (crc32) -->
  <exec_depend>zlib</exec_depend>
  <!-- ray (hzd-library on a Ray cluster, optional) has no rosdep key: ros2_ws/requirements.txt installs it -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
