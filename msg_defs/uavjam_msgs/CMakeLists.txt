cmake_minimum_required(VERSION 3.16)
project(uavjam_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Plan.msg"
  "msg/SecrecyStatus.msg"
  "msg/UavState.msg"
  "msg/UploadStatus.msg"
  "action/Replan.action"
  "action/FlyPlan.action"
  DEPENDENCIES std_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
