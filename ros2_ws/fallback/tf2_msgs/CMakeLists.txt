# tf2_msgs/msg/TFMessage with its standard definition, for machines whose ROS 2 has no tf2_msgs (the PyPI
# wheels). ros2_ws/bootstrap.sh builds this package only when the ament index lacks tf2_msgs, so it never
# shadows the real package of a full ROS install.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
