<?xml version="1.0"?>
<!-- One leg of mini13: hip roll, hip pitch, knee pitch, ankle pitch, ankle roll.
     reflect = 1 for the left leg, -1 for the right: it mirrors the hip offset, the sole's
     offset (inward) and the roll axes (positive roll swings either leg outward). -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="box_inertia" params="m x y z">
    <inertia ixx="${m * (y * y + z * z) / 12}" ixy="0" ixz="0" iyy="${m * (x * x + z * z) / 12}" iyz="0" izz="${m * (x * x + y * y) / 12}"/>
  </xacro:macro>

  <xacro:macro name="leg" params="side reflect">
    <joint name="${side}_hip_roll" type="revolute">
      <parent link="pelvis"/>
      <child link="${side}_hip_link"/>
      <origin xyz="0 ${reflect * hip_y} ${-hip_z}" rpy="0 0 0"/>
      <axis xyz="${reflect} 0 0"/>
      <limit lower="-0.5" upper="0.5" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_hip_link">
      <!-- the hip servo: mass, no collision shape (it sits inside the pelvis and thigh) -->
      <inertial>
        <origin xyz="0 0 ${-hip_pitch_z / 2}" rpy="0 0 0"/>
        <mass value="0.05"/>
        <xacro:box_inertia m="0.05" x="0.02" y="0.02" z="${hip_pitch_z}"/>
      </inertial>
      <visual><origin xyz="0 0 ${-hip_pitch_z / 2}"/><geometry><cylinder radius="0.012" length="${hip_pitch_z}"/></geometry></visual>
    </link>

    <joint name="${side}_hip_pitch" type="revolute">
      <parent link="${side}_hip_link"/>
      <child link="${side}_thigh"/>
      <origin xyz="0 0 ${-hip_pitch_z}" rpy="0 0 0"/>
      <axis xyz="0 -1 0"/>
      <limit lower="-1.0" upper="1.8" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_thigh">
      <!-- the inertial frame is turned about z: the square section makes it the same box -->
      <inertial>
        <origin xyz="0 0 ${-thigh / 2}" rpy="0 0 ${reflect * 0.3}"/>
        <mass value="0.30"/>
        <xacro:box_inertia m="0.30" x="0.04" y="0.04" z="0.08"/>
      </inertial>
      <visual><origin xyz="0 0 ${-thigh / 2}"/><geometry><mesh filename="package://mini13_description/meshes/thigh.stl"/></geometry></visual>
      <collision><origin xyz="0 0 ${-thigh / 2}"/><geometry><mesh filename="package://mini13_description/meshes/thigh.stl"/></geometry></collision>
    </link>

    <joint name="${side}_knee_pitch" type="revolute">
      <parent link="${side}_thigh"/>
      <child link="${side}_shank"/>
      <origin xyz="0 0 ${-thigh}" rpy="0 0 0"/>
      <axis xyz="0 1 0"/>
      <limit lower="-0.05" upper="2.2" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_shank">
      <inertial>
        <origin xyz="0 0 ${-shank / 2}" rpy="0 0 ${reflect * 0.4}"/>
        <mass value="0.25"/>
        <xacro:box_inertia m="0.25" x="0.035" y="0.035" z="0.08"/>
      </inertial>
      <visual><origin xyz="0 0 ${-shank / 2}"/><geometry><mesh filename="package://mini13_description/meshes/shank.stl"/></geometry></visual>
      <collision><origin xyz="0 0 ${-shank / 2}"/><geometry><mesh filename="package://mini13_description/meshes/shank.stl"/></geometry></collision>
    </link>

    <joint name="${side}_ankle_pitch" type="revolute">
      <parent link="${side}_shank"/>
      <child link="${side}_ankle_link"/>
      <origin xyz="0 0 ${-shank}" rpy="0 0 0"/>
      <axis xyz="0 -1 0"/>
      <limit lower="-1.0" upper="1.0" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_ankle_link">
      <inertial>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <mass value="0.03"/>
        <inertia ixx="2e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="2e-6"/>
      </inertial>
    </link>

    <joint name="${side}_ankle_roll" type="revolute">
      <parent link="${side}_ankle_link"/>
      <child link="${side}_foot"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="${reflect} 0 0"/>
      <limit lower="-0.5" upper="0.5" effort="${effort}" velocity="${velocity}"/>
      <dynamics damping="${damping}" friction="0"/>
    </joint>
    <link name="${side}_foot">
      <!-- the sole sits 5 mm inward of the ankle: the two soles are mirror images -->
      <inertial>
        <origin xyz="${foot_x} ${-reflect * foot_y} ${-foot_z}" rpy="0 0 0"/>
        <mass value="0.12"/>
        <xacro:box_inertia m="0.12" x="0.10" y="0.05" z="0.015"/>
      </inertial>
      <visual><origin xyz="${foot_x} ${-reflect * foot_y} ${-foot_z}"/><geometry><mesh filename="package://mini13_description/meshes/foot.stl"/></geometry></visual>
      <collision><origin xyz="${foot_x} ${-reflect * foot_y} ${-foot_z}"/><geometry><mesh filename="package://mini13_description/meshes/foot.stl"/></geometry></collision>
    </link>
  </xacro:macro>
</robot>
