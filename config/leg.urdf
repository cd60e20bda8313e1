<?xml version="1.0"?>
<!--
  The default hopping leg (DESIGN.md): a 90 kg body on a vertical slider, a 0.50 m / 5 kg thigh,
  a 0.50 m / 2 kg shank, a point foot under the hip. Hip abduction is modelled and locked by the
  model loader (config: robot.locked_joints). All joints rotate about +y (sagittal plane); with
  q_hip = q_knee = 0 the leg hangs straight down. A bent knee (q_knee > 0) points forward: the foot
  is under the hip when q_hip = -q_knee / 2.
  World frame z up; the slider's position is the body (hip) height above the ground.
-->
<robot name="hil_leg">
  <link name="world"/>

  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="90.0"/>
      <!-- 0.6 x 0.3 x 0.2 m box -->
      <inertia ixx="0.975" ixy="0" ixz="0" iyy="3.0" iyz="0" izz="3.375"/>
    </inertial>
  </link>
  <joint name="slider" type="prismatic">
    <parent link="world"/>
    <child link="body"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="2.5" effort="0" velocity="20"/>
  </joint>

  <link name="hip_abad_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="hip_abad" type="revolute">
    <parent link="body"/>
    <child link="hip_abad_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="20"/>
  </joint>

  <link name="thigh">
    <inertial>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <mass value="5.0"/>
      <!-- slender rod, m L^2 / 12 -->
      <inertia ixx="0.104167" ixy="0" ixz="0" iyy="0.104167" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="hip_pitch" type="revolute">
    <parent link="hip_abad_link"/>
    <child link="thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.0" effort="900" velocity="12"/>
  </joint>

  <link name="shank">
    <inertial>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.041667" ixy="0" ixz="0" iyy="0.041667" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <joint name="knee" type="revolute">
    <parent link="thigh"/>
    <child link="shank"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.8" effort="900" velocity="12"/>
  </joint>

  <link name="foot"/>
  <joint name="foot_fixed" type="fixed">
    <parent link="shank"/>
    <child link="foot"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
  </joint>
</robot>
