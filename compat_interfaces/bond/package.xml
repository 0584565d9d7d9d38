<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bond</name>
  <version>4.0.0</version>
  <description>
    Compatible copy of the bond interfaces (Status, Constants), built by terrain_deform's
    `make setup` only where no bond package is installed. The definitions are those of bond 4.0.0
    in ros/bond_core (branch ros2), Copyright (c) 2009 Willow Garage, Inc., BSD 3-Clause License;
    same names, fields and types, so the type hashes match.
  </description>
  <maintainer email="maintainers@terrain-deform.dev">terrain_deform maintainers</maintainer>
  <license>BSD-3-Clause</license>
  <url type="website">https://github.com/ros/bond_core/tree/ros2/bond</url>
  <author>Stuart Glaser</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <build_depend>builtin_interfaces</build_depend>
  <build_depend>std_msgs</build_depend>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
    <!-- Marks this copy as terrain_deform's: `make setup` rebuilds it when its sources change. -->
    <terrain_deform_compat_interfaces/>
  </export>
</package>
