<?xml version="1.0"?>
<!-- A ROS-style package manifest, as vendor description packages have; lccfw does not read it. -->
<package format="3">
  <name>mini13_description</name>
  <version>0.1.0</version>
  <description>mini13: a 13-DOF, 3.3 kg humanoid made by the lccfw project to test lccfw robots import</description>
  <maintainer email="none@example.invalid">lccfw</maintainer>
  <license>MIT</license>
  <exec_depend>xacro</exec_depend>
</package>
