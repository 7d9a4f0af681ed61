cmake_minimum_required(VERSION 3.8)
project(ctamd_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/ActuatorState.msg"
  "msg/ControllerState.msg"
  "msg/EngineCommand.msg"
  "msg/EngineState.msg"
  "msg/TrajectoryMetrics.msg"
  "msg/ValveEvent.msg"
  "msg/ValveTrajectory.msg"
  "srv/PlanTrajectory.srv"
  "srv/SetFault.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
