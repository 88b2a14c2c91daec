<?xml version="1.0"?>
<!-- mini13: a 13-DOF, 3.3 kg humanoid, written by the lccfw project in the form vendor description
     packages take (xacro with a leg macro, package:// meshes, STL and DAE, fixed joints, a sensor
     frame), to be imported with `lccfw robots import`. See robots/mini13/README.md. -->
<robot name="mini13" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="effort" value="4.0"/>      <!-- [N m], a small servo's stall torque -->
  <xacro:property name="velocity" value="6.0"/>    <!-- [rad/s] -->
  <xacro:property name="damping" value="0.01"/>    <!-- [N m s/rad] -->
  <xacro:property name="hip_y" value="0.035"/>
  <xacro:property name="hip_z" value="0.02"/>
  <xacro:property name="hip_pitch_z" value="0.025"/>
  <xacro:property name="thigh" value="0.10"/>
  <xacro:property name="shank" value="0.10"/>
  <xacro:property name="foot_x" value="0.01"/>
  <xacro:property name="foot_y" value="0.005"/>
  <xacro:property name="foot_z" value="0.025"/>

  <xacro:include filename="$(find mini13_description)/urdf/leg.xacro"/>

  <link name="base_footprint"/>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="pelvis"/>
    <origin xyz="0 0 0.2775" rpy="0 0 0"/>
  </joint>

  <link name="pelvis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.50"/>
      <xacro:box_inertia m="0.50" x="0.07" y="0.10" z="0.03"/>
    </inertial>
    <visual><geometry><mesh filename="package://mini13_description/meshes/pelvis.stl"/></geometry></visual>
    <collision><geometry><mesh filename="package://mini13_description/meshes/pelvis.stl"/></geometry></collision>
  </link>

  <joint name="back_roll" type="revolute">
    <parent link="pelvis"/>
    <child link="torso"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="0.8" effort="${effort}" velocity="${velocity}"/>
    <dynamics damping="${damping}" friction="0"/>
  </joint>
  <link name="torso">
    <!-- inertial frame turned a quarter turn about z: its x axis is the box's y (0.11 m) -->
    <inertial>
      <origin xyz="0 0 0.0525" rpy="0 0 1.5707963267948966"/>
      <mass value="0.90"/>
      <xacro:box_inertia m="0.90" x="0.11" y="0.07" z="0.095"/>
    </inertial>
    <visual><origin xyz="0 0 0.0525"/><geometry><mesh filename="package://mini13_description/meshes/torso.dae"/></geometry></visual>
    <collision><origin xyz="0 0 0.0525"/><geometry><mesh filename="package://mini13_description/meshes/torso.dae"/></geometry></collision>
  </link>

  <!-- the IMU: a frame on a fixed joint, no mass, as vendor files have it -->
  <link name="imu_link"/>
  <joint name="imu_joint" type="fixed">
    <parent link="torso"/>
    <child link="imu_link"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
  </joint>

  <!-- the head is bolted on: a fixed joint to a link with mass -->
  <joint name="head_joint" type="fixed">
    <parent link="torso"/>
    <child link="head"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
  <link name="head">
    <inertial>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="5.4e-5" ixy="0" ixz="0" iyy="5.4e-5" iyz="0" izz="5.4e-5"/>
    </inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><sphere radius="0.03"/></geometry></collision>
  </link>

  <xacro:macro name="arm" params="side reflect">
    <joint name="${side}_shoulder_pitch" type="revolute">
      <parent link="torso"/>
      <child link="${side}_arm"/>
      <origin xyz="0 ${reflect * 0.085} 0.085" rpy="0 0 0"/>
      <axis xyz="0 -1 0"/>
      <limit lower="-2.0" upper="2.0" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_arm">
      <inertial>
        <origin xyz="0 0 -0.05" rpy="0 0 0"/>
        <mass value="0.12"/>
        <inertia ixx="1.07e-4" ixy="0" ixz="0" iyy="1.07e-4" iyz="0" izz="1.35e-5"/>
      </inertial>
      <visual><origin xyz="0 0 -0.05"/><geometry><cylinder radius="0.015" length="0.10"/></geometry></visual>
      <collision><origin xyz="0 0 -0.05"/><geometry><cylinder radius="0.015" length="0.10"/></geometry></collision>
    </link>
  </xacro:macro>

  <xacro:arm side="left" reflect="1"/>
  <xacro:arm side="right" reflect="-1"/>
  <xacro:leg side="left" reflect="1"/>
  <xacro:leg side="right" reflect="-1"/>
</robot>
