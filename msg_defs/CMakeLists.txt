cmake_minimum_required(VERSION 3.16)
project(terrain_deform_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Explosion.msg"
  "msg/HeightMap.msg"
  "msg/HeightMapUpdate.msg"
  "msg/BodyContact.msg"
  "msg/ContactLaw.msg"
  "msg/TerrainEdit.msg"
  "srv/Explode.srv"
  "srv/GetHeights.srv"
  "srv/LoadMap.srv"
  "srv/SaveMap.srv"
  "srv/ModifyTerrain.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs nav_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
