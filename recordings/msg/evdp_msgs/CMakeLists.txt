cmake_minimum_required(VERSION 3.8)
project(evdp_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RigSample.msg"
  "msg/TwinPrediction.msg"
  "msg/Residual.msg"
  "msg/Diagnostics.msg"
  "msg/FaultEvent.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
