<?xml version="1.0"?>
<!--
  Tutu: a 12-DoF quadruped model for the Tutu runtime (sim, FK, IK, policy contracts).
  The technical report gives no geometry, so this uses Go2-class numbers (public specs)
  plus chosen values; urdf/README.md says where every number comes from.
  Frames: base x forward, y left, z up. Joint order: FL, FR, RL, RR; each hip, thigh, calf.
  Sensor links use the ROS body convention (x forward), not the optical convention.
-->
<robot name="tutu">
  <!-- MuJoCo-only: keep every fixed-joint link as its own body. ROS tools ignore this. -->
  <mujoco>
    <compiler discardvisual="true" fusestatic="false" balanceinertia="true" angle="radian"/>
  </mujoco>

  <link name="base">
    <inertial>
      <origin xyz="0.021 0 -0.005" rpy="0 0 0"/>
      <mass value="6.9"/>
      <inertia ixx="0.0126" ixy="0" ixz="0" iyy="0.0888" iyz="0" izz="0.0864"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.376 0.094 0.114"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.376 0.094 0.114"/></geometry>
    </collision>
  </link>

  <!-- FL leg -->
  <joint name="FL_hip_joint" type="revolute">
    <origin xyz="0.1934 0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="FL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FL_hip">
    <inertial>
      <origin xyz="-0.005 0.01 0" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00072" iyz="0" izz="0.00045"/>
    </inertial>
    <visual>
      <origin xyz="0 0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="FL_thigh_joint" type="revolute">
    <origin xyz="0 0.0955 0" rpy="0 0 0"/>
    <parent link="FL_hip"/>
    <child link="FL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FL_thigh">
    <inertial>
      <origin xyz="-0.004 -0.02 -0.03" rpy="0 0 0"/>
      <mass value="1.15"/>
      <inertia ixx="0.00446" ixy="0" ixz="0" iyy="0.00459" iyz="0" izz="0.000355"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="FL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_thigh"/>
    <child link="FL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.8378" effort="45.4" velocity="15.7"/>
  </joint>
  <link name="FL_calf">
    <inertial>
      <origin xyz="0.005 0 -0.11" rpy="0 0 0"/>
      <mass value="0.16"/>
      <inertia ixx="0.00054" ixy="0" ixz="0" iyy="0.00054" iyz="0" izz="1.35e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </collision>
  </link>
  <joint name="FL_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_calf"/>
    <child link="FL_foot"/>
  </joint>
  <link name="FL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.7e-06" ixy="0" ixz="0" iyy="7.7e-06" iyz="0" izz="7.7e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>

  <!-- FR leg -->
  <joint name="FR_hip_joint" type="revolute">
    <origin xyz="0.1934 -0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="FR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FR_hip">
    <inertial>
      <origin xyz="-0.005 -0.01 0" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00072" iyz="0" izz="0.00045"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="FR_thigh_joint" type="revolute">
    <origin xyz="0 -0.0955 0" rpy="0 0 0"/>
    <parent link="FR_hip"/>
    <child link="FR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FR_thigh">
    <inertial>
      <origin xyz="-0.004 0.02 -0.03" rpy="0 0 0"/>
      <mass value="1.15"/>
      <inertia ixx="0.00446" ixy="0" ixz="0" iyy="0.00459" iyz="0" izz="0.000355"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="FR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_thigh"/>
    <child link="FR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.8378" effort="45.4" velocity="15.7"/>
  </joint>
  <link name="FR_calf">
    <inertial>
      <origin xyz="0.005 0 -0.11" rpy="0 0 0"/>
      <mass value="0.16"/>
      <inertia ixx="0.00054" ixy="0" ixz="0" iyy="0.00054" iyz="0" izz="1.35e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </collision>
  </link>
  <joint name="FR_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_calf"/>
    <child link="FR_foot"/>
  </joint>
  <link name="FR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.7e-06" ixy="0" ixz="0" iyy="7.7e-06" iyz="0" izz="7.7e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>

  <!-- RL leg -->
  <joint name="RL_hip_joint" type="revolute">
    <origin xyz="-0.1934 0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RL_hip">
    <inertial>
      <origin xyz="0.005 0.01 0" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00072" iyz="0" izz="0.00045"/>
    </inertial>
    <visual>
      <origin xyz="0 0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="RL_thigh_joint" type="revolute">
    <origin xyz="0 0.0955 0" rpy="0 0 0"/>
    <parent link="RL_hip"/>
    <child link="RL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RL_thigh">
    <inertial>
      <origin xyz="-0.004 -0.02 -0.03" rpy="0 0 0"/>
      <mass value="1.15"/>
      <inertia ixx="0.00446" ixy="0" ixz="0" iyy="0.00459" iyz="0" izz="0.000355"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="RL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_thigh"/>
    <child link="RL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.8378" effort="45.4" velocity="15.7"/>
  </joint>
  <link name="RL_calf">
    <inertial>
      <origin xyz="0.005 0 -0.11" rpy="0 0 0"/>
      <mass value="0.16"/>
      <inertia ixx="0.00054" ixy="0" ixz="0" iyy="0.00054" iyz="0" izz="1.35e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </collision>
  </link>
  <joint name="RL_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_calf"/>
    <child link="RL_foot"/>
  </joint>
  <link name="RL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.7e-06" ixy="0" ixz="0" iyy="7.7e-06" iyz="0" izz="7.7e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>

  <!-- RR leg -->
  <joint name="RR_hip_joint" type="revolute">
    <origin xyz="-0.1934 -0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RR_hip">
    <inertial>
      <origin xyz="0.005 -0.01 0" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00072" iyz="0" izz="0.00045"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.08 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="RR_thigh_joint" type="revolute">
    <origin xyz="0 -0.0955 0" rpy="0 0 0"/>
    <parent link="RR_hip"/>
    <child link="RR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RR_thigh">
    <inertial>
      <origin xyz="-0.004 0.02 -0.03" rpy="0 0 0"/>
      <mass value="1.15"/>
      <inertia ixx="0.00446" ixy="0" ixz="0" iyy="0.00459" iyz="0" izz="0.000355"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="RR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_thigh"/>
    <child link="RR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.8378" effort="45.4" velocity="15.7"/>
  </joint>
  <link name="RR_calf">
    <inertial>
      <origin xyz="0.005 0 -0.11" rpy="0 0 0"/>
      <mass value="0.16"/>
      <inertia ixx="0.00054" ixy="0" ixz="0" iyy="0.00054" iyz="0" izz="1.35e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.013" length="0.16"/></geometry>
    </collision>
  </link>
  <joint name="RR_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_calf"/>
    <child link="RR_foot"/>
  </joint>
  <link name="RR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.7e-06" ixy="0" ixz="0" iyy="7.7e-06" iyz="0" izz="7.7e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>

  <!-- sensor frames (fixed to the trunk) -->
  <joint name="imu_joint" type="fixed">
    <origin xyz="-0.02 0 0.03" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="imu"/>
  </joint>
  <link name="imu">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.005"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="lidar_joint" type="fixed">
    <origin xyz="0.2 0 0.1" rpy="0 0.2 0"/>
    <parent link="base"/>
    <child link="lidar"/>
  </joint>
  <link name="lidar">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="1e-05" ixy="0" ixz="0" iyy="1e-05" iyz="0" izz="1e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.04"/></geometry>
    </visual>
  </link>
  <joint name="camera_front_joint" type="fixed">
    <origin xyz="0.3 0 0.04" rpy="0 0.1 0"/>
    <parent link="base"/>
    <child link="camera_front"/>
  </joint>
  <link name="camera_front">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.03 0.02"/></geometry>
    </visual>
  </link>
  <joint name="camera_left_joint" type="fixed">
    <origin xyz="0.05 0.055 0.03" rpy="0 0.1 1.5708"/>
    <parent link="base"/>
    <child link="camera_left"/>
  </joint>
  <link name="camera_left">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.03 0.02"/></geometry>
    </visual>
  </link>
  <joint name="camera_right_joint" type="fixed">
    <origin xyz="0.05 -0.055 0.03" rpy="0 0.1 -1.5708"/>
    <parent link="base"/>
    <child link="camera_right"/>
  </joint>
  <link name="camera_right">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="2e-06" ixy="0" ixz="0" iyy="2e-06" iyz="0" izz="2e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.03 0.02"/></geometry>
    </visual>
  </link>
</robot>
