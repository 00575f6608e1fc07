# The dependencies src/*/package.xml may declare, each looked up in ros/rosdistro at the commit below:
#   keys:         rosdep keys: the rosdistro file that defines each and what `rosdep install` installs for
#                 it on Ubuntu (noble) and Debian; imports: the Python import names (or C header) it
#                 provides; via: the pip requirement chain for a name the key installs only as a requirement
#                 of its pip package.
#   ros_packages: ROS packages released in jazzy/distribution.yaml (repository, release version); a ROS
#                 package's import name is its package name.
#   unkeyed:      imports that no rosdep file has a key for: package.xml cannot name them (rosdep would
#                 fail on the whole package), ros2_ws/requirements.txt installs them from PyPI.
# tests/test_packaging.py checks every package.xml against this file and every import against package.xml.
# To re-check: fetch ros/rosdistro and look each key up in rosdep/base.yaml, rosdep/python.yaml and each
# package in jazzy/distribution.yaml (a key that is gone or renamed there is a rosdep failure here).
checked: '2026-12-24'
rosdistro: https://github.com/ros/rosdistro
rosdistro_commit: 8468e88ccd523427f9131e39d2af0938f1c298b2
rosdistro_commit_date: '2026-08-22'
distribution: jazzy
keys:
  python3-numpy:
    file: rosdep/python.yaml
    ubuntu: apt python3-numpy
    debian: apt python3-numpy
    imports: [numpy]
  python3-scipy:
    file: rosdep/python.yaml
    ubuntu: apt python3-scipy
    debian: apt python3-scipy
    imports: [scipy]
  python3-yaml:
    file: rosdep/python.yaml
    ubuntu: apt python3-yaml
    debian: apt python3-yaml
    imports: [yaml]
  python3-matplotlib:
    file: rosdep/python.yaml
    ubuntu: apt python3-matplotlib
    debian: apt python3-matplotlib
    imports: [matplotlib]
  python3-pytest:
    file: rosdep/python.yaml
    ubuntu: apt python3-pytest
    debian: apt python3-pytest
    imports: [pytest]
  python3-hypothesis:
    file: rosdep/python.yaml
    ubuntu: apt python3-hypothesis
    debian: apt python3-hypothesis
    imports: [hypothesis]
  python3-setuptools:
    file: rosdep/python.yaml
    ubuntu: apt python3-setuptools
    debian: apt python3-setuptools
    imports: [setuptools]
  casadi-pip:
    file: rosdep/python.yaml
    ubuntu: pip casadi
    debian: pip casadi
    imports: [casadi]
  python3-mujoco-pip:
    file: rosdep/python.yaml
    ubuntu: pip mujoco
    debian: pip mujoco
    imports: [mujoco]
  python3-rosbags-pip:
    file: rosdep/python.yaml
    ubuntu: pip rosbags
    debian: pip rosbags
    imports: [rosbags]
  mcap-ros2-support:
    file: rosdep/python.yaml
    ubuntu: pip mcap-ros2-support
    debian: pip mcap-ros2-support
    imports: [mcap_ros2, mcap, zstandard]
    via:
      mcap: [mcap-ros2-support, mcap]
      zstandard: [mcap-ros2-support, mcap, zstandard]
  zlib:
    file: rosdep/base.yaml
    ubuntu: apt zlib1g-dev
    debian: apt zlib1g-dev
    imports: [zlib.h]
ros_packages:
  action_msgs: {repository: rcl_interfaces, version: 2.0.4-1}
  ament_cmake: {repository: ament_cmake, version: 2.5.6-2}
  ament_index_python: {repository: ament_index, version: 1.8.4-1}
  builtin_interfaces: {repository: rcl_interfaces, version: 2.0.4-1}
  diagnostic_msgs: {repository: common_interfaces, version: 5.3.8-1}
  geometry_msgs: {repository: common_interfaces, version: 5.3.8-1}
  lifecycle_msgs: {repository: rcl_interfaces, version: 2.0.4-1}
  nav_msgs: {repository: common_interfaces, version: 5.3.8-1}
  pinocchio: {repository: pinocchio, version: 4.1.0-1}
  rcl_interfaces: {repository: rcl_interfaces, version: 2.0.4-1}
  rclpy: {repository: rclpy, version: 7.1.11-1}
  rosgraph_msgs: {repository: rcl_interfaces, version: 2.0.4-1}
  rosidl_default_generators: {repository: rosidl_defaults, version: 1.6.1-1}
  rosidl_default_runtime: {repository: rosidl_defaults, version: 1.6.1-1}
  sensor_msgs: {repository: common_interfaces, version: 5.3.8-1}
  std_msgs: {repository: common_interfaces, version: 5.3.8-1}
  std_srvs: {repository: common_interfaces, version: 5.3.8-1}
  tf2_msgs: {repository: geometry2, version: 0.36.22-1}
unkeyed:
  ray: {pip: ray, why: 'no rosdep key in rosdep/*.yaml; optional (hzd-library --ray-address), its absence is one clear error'}
  foxglove: {pip: foxglove-sdk, why: 'no rosdep key in rosdep/*.yaml; jazzy releases foxglove_bridge (C++) and foxglove_sdk_vendor,
      not the Python SDK'}
