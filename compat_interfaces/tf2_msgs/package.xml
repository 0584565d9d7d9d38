<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>
    Compatible copy of the tf2_msgs interfaces (TFMessage, TF2Error, FrameGraph, LookupTransform),
    built by terrain_deform's `make setup` only where no tf2_msgs is installed. The definitions are
    those of tf2_msgs 0.36.4 in ros2/geometry2 (branch jazzy), Copyright (c) 2008 Willow Garage,
    Inc., BSD 3-Clause License; same names, fields and types, so the type hashes match.
  </description>
  <maintainer email="maintainers@terrain-deform.dev">terrain_deform maintainers</maintainer>
  <license>BSD-3-Clause</license>
  <url type="website">https://github.com/ros2/geometry2/tree/jazzy/tf2_msgs</url>
  <author>Eitan Marder-Eppstein</author>
  <author email="tfoote@osrfoundation.org">Tully Foote</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
    <!-- Marks this copy as terrain_deform's: `make setup` rebuilds it when its sources change. -->
    <terrain_deform_compat_interfaces/>
  </export>
</package>
