<?xml version="1.0"?>
<!-- drafted by lccfw robots import from mini13.urdf.xacro -->
<robot name="mini13">
  <link name="pelvis">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <mass value="0.50" />
      <inertia ixx="0.00045416666666666674" ixy="0" ixz="0" iyy="0.0002416666666666667" iyz="0" izz="0.0006208333333333335" />
    </inertial>
    <visual>
      <geometry>
        <mesh filename="meshes/pelvis.stl" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/pelvis.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="back_roll" type="revolute">
    <parent link="pelvis" />
    <child link="torso" />
    <origin rpy="0 0 0" xyz="0 0 0.02" />
    <axis xyz="1 0 0" />
    <limit effort="4.0" lower="-0.8" upper="0.8" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="torso">
    <inertial>
      <origin rpy="0 0 1.5707963267948966" xyz="0 0 0.0525" />
      <mass value="0.90" />
      <inertia ixx="0.001044375" ixy="0" ixz="0" iyy="0.0015843749999999998" iyz="0" izz="0.001275" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.0525" />
      <geometry>
        <mesh filename="meshes/torso.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0525" />
      <geometry>
        <mesh filename="meshes/torso.stl" />
      </geometry>
    </collision>
  </link>
  <link name="imu_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0" />
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0" />
    </inertial>
  </link>
  <joint name="imu_joint" type="fixed">
    <parent link="torso" />
    <child link="imu_link" />
    <origin rpy="0 0 0" xyz="0 0 0.03" />
  </joint>
  <joint name="head_joint" type="fixed">
    <parent link="torso" />
    <child link="head" />
    <origin rpy="0 0 0" xyz="0 0 0.10" />
  </joint>
  <link name="head">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0.035" />
      <mass value="0.15" />
      <inertia ixx="5.4e-5" ixy="0" ixz="0" iyy="5.4e-5" iyz="0" izz="5.4e-5" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.035" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.035" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <joint name="left_shoulder_pitch" type="revolute">
    <parent link="torso" />
    <child link="left_arm" />
    <origin rpy="0 0 0" xyz="0 0.085 0.085" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-2.0" upper="2.0" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_arm">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 -0.05" />
      <mass value="0.12" />
      <inertia ixx="1.07e-4" ixy="0" ixz="0" iyy="1.07e-4" iyz="0" izz="1.35e-5" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <cylinder length="0.10" radius="0.015" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <cylinder length="0.10" radius="0.015" />
      </geometry>
    </collision>
  </link>
  <joint name="right_shoulder_pitch" type="revolute">
    <parent link="torso" />
    <child link="right_arm" />
    <origin rpy="0 0 0" xyz="0 -0.085 0.085" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-2.0" upper="2.0" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_arm">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 -0.05" />
      <mass value="0.12" />
      <inertia ixx="1.07e-4" ixy="0" ixz="0" iyy="1.07e-4" iyz="0" izz="1.35e-5" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <cylinder length="0.10" radius="0.015" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <cylinder length="0.10" radius="0.015" />
      </geometry>
    </collision>
  </link>
  <joint name="left_hip_roll" type="revolute">
    <parent link="pelvis" />
    <child link="left_hip_link" />
    <origin rpy="0 0 0" xyz="0 0.035 -0.02" />
    <axis xyz="1 0 0" />
    <limit effort="4.0" lower="-0.5" upper="0.5" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_hip_link">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 -0.0125" />
      <mass value="0.05" />
      <inertia ixx="4.270833333333334e-06" ixy="0" ixz="0" iyy="4.270833333333334e-06" iyz="0" izz="3.3333333333333337e-06" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0125" />
      <geometry>
        <cylinder length="0.025" radius="0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="left_hip_pitch" type="revolute">
    <parent link="left_hip_link" />
    <child link="left_thigh" />
    <origin rpy="0 0 0" xyz="0 0 -0.025" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-1.0" upper="1.8" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_thigh">
    <inertial>
      <origin rpy="0 0 0.3" xyz="0 0 -0.05" />
      <mass value="0.30" />
      <inertia ixx="0.00019999999999999998" ixy="0" ixz="0" iyy="0.00019999999999999998" iyz="0" izz="8e-05" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/thigh.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/thigh.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="left_knee_pitch" type="revolute">
    <parent link="left_thigh" />
    <child link="left_shank" />
    <origin rpy="0 0 0" xyz="0 0 -0.1" />
    <axis xyz="0 1 0" />
    <limit effort="4.0" lower="-0.05" upper="2.2" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_shank">
    <inertial>
      <origin rpy="0 0 0.4" xyz="0 0 -0.05" />
      <mass value="0.25" />
      <inertia ixx="0.00015885416666666668" ixy="0" ixz="0" iyy="0.00015885416666666668" iyz="0" izz="5.1041666666666676e-05" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/shank.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/shank.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="left_ankle_pitch" type="revolute">
    <parent link="left_shank" />
    <child link="left_ankle_link" />
    <origin rpy="0 0 0" xyz="0 0 -0.1" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-1.0" upper="1.0" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_ankle_link">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <mass value="0.03" />
      <inertia ixx="2e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="2e-6" />
    </inertial>
  </link>
  <joint name="left_ankle_roll" type="revolute">
    <parent link="left_ankle_link" />
    <child link="left_foot" />
    <origin rpy="0 0 0" xyz="0 0 0" />
    <axis xyz="1 0 0" />
    <limit effort="4.0" lower="-0.5" upper="0.5" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="left_foot">
    <inertial>
      <origin rpy="0 0 0" xyz="0.01 -0.005 -0.025" />
      <mass value="0.12" />
      <inertia ixx="2.725e-05" ixy="0" ixz="0" iyy="0.00010225000000000002" iyz="0" izz="0.00012500000000000003" />
    </inertial>
    <visual>
      <origin xyz="0.01 -0.005 -0.025" />
      <geometry>
        <mesh filename="meshes/foot.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.01 -0.005 -0.025" />
      <geometry>
        <mesh filename="meshes/foot.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="right_hip_roll" type="revolute">
    <parent link="pelvis" />
    <child link="right_hip_link" />
    <origin rpy="0 0 0" xyz="0 -0.035 -0.02" />
    <axis xyz="-1 0 0" />
    <limit effort="4.0" lower="-0.5" upper="0.5" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_hip_link">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 -0.0125" />
      <mass value="0.05" />
      <inertia ixx="4.270833333333334e-06" ixy="0" ixz="0" iyy="4.270833333333334e-06" iyz="0" izz="3.3333333333333337e-06" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0125" />
      <geometry>
        <cylinder length="0.025" radius="0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="right_hip_pitch" type="revolute">
    <parent link="right_hip_link" />
    <child link="right_thigh" />
    <origin rpy="0 0 0" xyz="0 0 -0.025" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-1.0" upper="1.8" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_thigh">
    <inertial>
      <origin rpy="0 0 -0.3" xyz="0 0 -0.05" />
      <mass value="0.30" />
      <inertia ixx="0.00019999999999999998" ixy="0" ixz="0" iyy="0.00019999999999999998" iyz="0" izz="8e-05" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/thigh.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/thigh.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="right_knee_pitch" type="revolute">
    <parent link="right_thigh" />
    <child link="right_shank" />
    <origin rpy="0 0 0" xyz="0 0 -0.1" />
    <axis xyz="0 1 0" />
    <limit effort="4.0" lower="-0.05" upper="2.2" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_shank">
    <inertial>
      <origin rpy="0 0 -0.4" xyz="0 0 -0.05" />
      <mass value="0.25" />
      <inertia ixx="0.00015885416666666668" ixy="0" ixz="0" iyy="0.00015885416666666668" iyz="0" izz="5.1041666666666676e-05" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/shank.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" />
      <geometry>
        <mesh filename="meshes/shank.stl" />
      </geometry>
    </collision>
  </link>
  <joint name="right_ankle_pitch" type="revolute">
    <parent link="right_shank" />
    <child link="right_ankle_link" />
    <origin rpy="0 0 0" xyz="0 0 -0.1" />
    <axis xyz="0 -1 0" />
    <limit effort="4.0" lower="-1.0" upper="1.0" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_ankle_link">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <mass value="0.03" />
      <inertia ixx="2e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="2e-6" />
    </inertial>
  </link>
  <joint name="right_ankle_roll" type="revolute">
    <parent link="right_ankle_link" />
    <child link="right_foot" />
    <origin rpy="0 0 0" xyz="0 0 0" />
    <axis xyz="-1 0 0" />
    <limit effort="4.0" lower="-0.5" upper="0.5" velocity="6.0" />
    <dynamics damping="0.01" friction="0" />
  </joint>
  <link name="right_foot">
    <inertial>
      <origin rpy="0 0 0" xyz="0.01 0.005 -0.025" />
      <mass value="0.12" />
      <inertia ixx="2.725e-05" ixy="0" ixz="0" iyy="0.00010225000000000002" iyz="0" izz="0.00012500000000000003" />
    </inertial>
    <visual>
      <origin xyz="0.01 0.005 -0.025" />
      <geometry>
        <mesh filename="meshes/foot.stl" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.01 0.005 -0.025" />
      <geometry>
        <mesh filename="meshes/foot.stl" />
      </geometry>
    </collision>
  </link>
</robot>
