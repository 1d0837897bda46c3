# Built by evslip.ros2.build_msgs (make ros2-msgs) with the rosidl generators from PyPI.
cmake_minimum_required(VERSION 3.16)
project(dvs_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Event.msg"
  "msg/EventArray.msg"
  DEPENDENCIES std_msgs builtin_interfaces)
include("${CMAKE_CURRENT_SOURCE_DIR}/../evslip_fix_imports.cmake")
ament_export_dependencies(rosidl_default_runtime)
ament_package()
