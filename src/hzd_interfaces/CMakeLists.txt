cmake_minimum_required(VERSION 3.8)
project(hzd_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(diagnostic_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Gait.msg"
  "msg/PlanProgress.msg"
  "srv/PlanGait.srv"
  "action/PlanGait.action"
  DEPENDENCIES std_msgs diagnostic_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
