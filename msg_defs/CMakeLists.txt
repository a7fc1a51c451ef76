cmake_minimum_required(VERSION 3.8)
project(comm_planner_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# The .msg files are the single source of truth; the offline tools register the same files
# into rosbags (comm_planner/io/bagio.py), and a test checks that the type hashes agree.
file(GLOB _msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "msg/*.msg")
list(SORT _msg_files)
rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msg_files}
  DEPENDENCIES std_msgs nav_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
