cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

set(interfaces
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
)
# An action needs action_msgs and unique_identifier_msgs (generating its goal/result/feedback
# services and messages); without them the action is left out and the rest still builds.
find_package(action_msgs QUIET)
find_package(unique_identifier_msgs QUIET)
if(action_msgs_FOUND AND unique_identifier_msgs_FOUND)
  list(APPEND interfaces "action/LookupTransform.action")
else()
  message(STATUS "tf2_msgs: action_msgs or unique_identifier_msgs missing, LookupTransform.action left out")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${interfaces}
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
