# Built by evslip.ros2.build_msgs (make ros2-msgs) with the rosidl generators from PyPI.
cmake_minimum_required(VERSION 3.16)
project(control_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/GripperCommand.msg"
  "action/GripperCommand.action"
  DEPENDENCIES action_msgs)
include("${CMAKE_CURRENT_SOURCE_DIR}/../evslip_fix_imports.cmake")
ament_export_dependencies(rosidl_default_runtime)
ament_package()
