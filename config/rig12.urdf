<?xml version="1.0"?>
<!--
  A 12-actuator bench rig (bench/, issue 9): the actuators of a quadruped, three per leg on four
  CAN buses, each turning its own flywheel about a vertical axis (no gravity torque, no contact).
  Used to measure the control loop with 12 motors on 4 buses against the emulator.
-->
<robot name="hil_rig12">
  <link name="world"/>
  <link name="fl_abad_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fl_abad" type="revolute">
    <parent link="world"/>
    <child link="fl_abad_wheel"/>
    <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="fl_hip_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fl_hip" type="revolute">
    <parent link="world"/>
    <child link="fl_hip_wheel"/>
    <origin xyz="0.3 0.0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="fl_knee_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fl_knee" type="revolute">
    <parent link="world"/>
    <child link="fl_knee_wheel"/>
    <origin xyz="0.6 0.0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="fr_abad_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fr_abad" type="revolute">
    <parent link="world"/>
    <child link="fr_abad_wheel"/>
    <origin xyz="0.0 0.3 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="fr_hip_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fr_hip" type="revolute">
    <parent link="world"/>
    <child link="fr_hip_wheel"/>
    <origin xyz="0.3 0.3 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="fr_knee_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="fr_knee" type="revolute">
    <parent link="world"/>
    <child link="fr_knee_wheel"/>
    <origin xyz="0.6 0.3 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rl_abad_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rl_abad" type="revolute">
    <parent link="world"/>
    <child link="rl_abad_wheel"/>
    <origin xyz="0.0 0.6 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rl_hip_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rl_hip" type="revolute">
    <parent link="world"/>
    <child link="rl_hip_wheel"/>
    <origin xyz="0.3 0.6 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rl_knee_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rl_knee" type="revolute">
    <parent link="world"/>
    <child link="rl_knee_wheel"/>
    <origin xyz="0.6 0.6 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rr_abad_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rr_abad" type="revolute">
    <parent link="world"/>
    <child link="rr_abad_wheel"/>
    <origin xyz="0.0 0.9 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rr_hip_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rr_hip" type="revolute">
    <parent link="world"/>
    <child link="rr_hip_wheel"/>
    <origin xyz="0.3 0.9 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
  <link name="rr_knee_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="rr_knee" type="revolute">
    <parent link="world"/>
    <child link="rr_knee_wheel"/>
    <origin xyz="0.6 0.9 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
</robot>
