cmake_minimum_required(VERSION 3.16)
project(glamr_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/BodyMotion.msg"
  "msg/BodyMotionArray.msg"
  "msg/CameraMotion.msg"
  "msg/HumanPose.msg"
  "msg/HumanPoseArray.msg"
  "msg/PersonObservation.msg"
  "msg/PersonObservationArray.msg"
  "msg/Trajectory.msg"
  "msg/TrajectoryArray.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
