<?xml version="1.0"?>
<!--
  A one-actuator test stand for joint diagnostics (hil diag, issue 7): the actuator's output
  shaft turns a flywheel about the vertical z axis, so gravity exerts no torque on it. No body,
  no foot, no ground. The flywheel is a 2 kg steel disc of radius 0.1 m: I = m r^2 / 2 =
  0.01 kg m^2 about the shaft (the actuator's own rotor inertia is added by the emulator from
  the catalogue, and a config's robot.flywheel_kg_m2 on top).
  The limits are the stand's hard stops (a mechanical end stop at +-12 rad, inside the MIT
  position range of +-12.5 rad).
-->
<robot name="hil_stand">
  <link name="world"/>
  <link name="flywheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="shaft" type="revolute">
    <parent link="world"/>
    <child link="flywheel"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.0" upper="12.0" effort="60" velocity="50"/>
  </joint>
</robot>
