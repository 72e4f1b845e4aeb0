cmake_minimum_required(VERSION 3.8)
project(grasp_fce_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ClusterFactors.msg"
  "msg/ClusterFactorArray.msg"
  "msg/GraspTarget.msg"
  "msg/GraspTargetArray.msg"
  "msg/ConveyorState.msg"
  "msg/RobotState.msg"
  "msg/PickOutcome.msg"
  "msg/ClusterTruth.msg"
  "msg/SceneTruth.msg"
  "srv/EvaluateFactors.srv"
  "srv/SetRate.srv"
  DEPENDENCIES std_msgs geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
