<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>grid_map_msgs</name>
  <version>2.2.1</version>
  <description>
    Compatible copy of the grid_map_msgs interfaces (GridMap, GridMapInfo and the four services),
    built by terrain_deform's `make setup` only where no grid_map_msgs is installed. The definitions
    are those of grid_map_msgs 2.2.1 in ANYbotics/grid_map (branch jazzy), Copyright 2019
    ANYbotics AG, BSD 3-Clause License; same names, fields and types, so the type hashes match.
  </description>
  <maintainer email="maintainers@terrain-deform.dev">terrain_deform maintainers</maintainer>
  <license>BSD-3-Clause</license>
  <url type="website">https://github.com/ANYbotics/grid_map/tree/jazzy/grid_map_msgs</url>
  <author>Péter Fankhauser</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
    <!-- Marks this copy as terrain_deform's: `make setup` rebuilds it when its sources change. -->
    <terrain_deform_compat_interfaces/>
  </export>
</package>
