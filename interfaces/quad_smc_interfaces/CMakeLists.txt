cmake_minimum_required(VERSION 3.16)
project(quad_smc_interfaces)
find_package(ament_cmake REQUIRED)
find_package(action_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "action/Takeoff.action" "action/GoTo.action" "action/FollowPath.action" "action/Land.action"
  DEPENDENCIES action_msgs geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
