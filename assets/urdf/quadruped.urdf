<?xml version="1.0"?>
<!-- quadimpact quadruped: body + four identical 2-DoF legs (hip, knee about the lateral y axis).
     Leg plane: x forward, z up. theta = 0 points a link straight down; positive rotation about +y
     swings the link backwards. Units: m, kg, kg*m^2, rad, N*m, rad/s. Total mass 10.0 kg. -->
<robot name="quadimpact_quadruped">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="7.0"/>
      <inertia ixx="0.0452667" ixy="0" ixz="0" iyy="0.151667" iyz="0" izz="0.185267"/></inertial>
    <visual><geometry><box size="0.5 0.26 0.1"/></geometry></visual>
    <collision><geometry><box size="0.5 0.26 0.1"/></geometry></collision>
  </link>
  <joint name="FL_hip" type="revolute">
    <parent link="base"/><child link="FL_thigh"/>
    <origin xyz="0.22 0.18 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="18" velocity="25"/>
  </joint>
  <link name="FL_thigh">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.45"/>
      <inertia ixx="0.00240375" ixy="0" ixz="0" iyy="0.00240375" iyz="0" izz="0.00012"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.21"/></geometry></collision>
  </link>
  <joint name="FL_knee" type="revolute">
    <parent link="FL_thigh"/><child link="FL_shank"/>
    <origin xyz="0 0 -0.25"/><axis xyz="0 1 0"/>
    <limit lower="0.05" upper="2.8" effort="18" velocity="25"/>
  </joint>
  <link name="FL_shank">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.25"/>
      <inertia ixx="0.00132083" ixy="0" ixz="0" iyy="0.00132083" iyz="0" izz="3.75e-05"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.19"/></geometry></collision>
  </link>
  <joint name="FL_foot_fixed" type="fixed">
    <parent link="FL_shank"/><child link="FL_foot"/>
    <origin xyz="0 0 -0.25"/>
  </joint>
  <link name="FL_foot">
    <inertial><origin xyz="0 0 0"/><mass value="0.05"/>
      <inertia ixx="8e-06" ixy="0" ixz="0" iyy="8e-06" iyz="0" izz="8e-06"/></inertial>
    <visual><geometry><sphere radius="0.02"/></geometry></visual>
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
  <joint name="FR_hip" type="revolute">
    <parent link="base"/><child link="FR_thigh"/>
    <origin xyz="0.22 -0.18 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="18" velocity="25"/>
  </joint>
  <link name="FR_thigh">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.45"/>
      <inertia ixx="0.00240375" ixy="0" ixz="0" iyy="0.00240375" iyz="0" izz="0.00012"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.21"/></geometry></collision>
  </link>
  <joint name="FR_knee" type="revolute">
    <parent link="FR_thigh"/><child link="FR_shank"/>
    <origin xyz="0 0 -0.25"/><axis xyz="0 1 0"/>
    <limit lower="0.05" upper="2.8" effort="18" velocity="25"/>
  </joint>
  <link name="FR_shank">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.25"/>
      <inertia ixx="0.00132083" ixy="0" ixz="0" iyy="0.00132083" iyz="0" izz="3.75e-05"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.19"/></geometry></collision>
  </link>
  <joint name="FR_foot_fixed" type="fixed">
    <parent link="FR_shank"/><child link="FR_foot"/>
    <origin xyz="0 0 -0.25"/>
  </joint>
  <link name="FR_foot">
    <inertial><origin xyz="0 0 0"/><mass value="0.05"/>
      <inertia ixx="8e-06" ixy="0" ixz="0" iyy="8e-06" iyz="0" izz="8e-06"/></inertial>
    <visual><geometry><sphere radius="0.02"/></geometry></visual>
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
  <joint name="HL_hip" type="revolute">
    <parent link="base"/><child link="HL_thigh"/>
    <origin xyz="-0.22 0.18 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="18" velocity="25"/>
  </joint>
  <link name="HL_thigh">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.45"/>
      <inertia ixx="0.00240375" ixy="0" ixz="0" iyy="0.00240375" iyz="0" izz="0.00012"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.21"/></geometry></collision>
  </link>
  <joint name="HL_knee" type="revolute">
    <parent link="HL_thigh"/><child link="HL_shank"/>
    <origin xyz="0 0 -0.25"/><axis xyz="0 1 0"/>
    <limit lower="0.05" upper="2.8" effort="18" velocity="25"/>
  </joint>
  <link name="HL_shank">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.25"/>
      <inertia ixx="0.00132083" ixy="0" ixz="0" iyy="0.00132083" iyz="0" izz="3.75e-05"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.19"/></geometry></collision>
  </link>
  <joint name="HL_foot_fixed" type="fixed">
    <parent link="HL_shank"/><child link="HL_foot"/>
    <origin xyz="0 0 -0.25"/>
  </joint>
  <link name="HL_foot">
    <inertial><origin xyz="0 0 0"/><mass value="0.05"/>
      <inertia ixx="8e-06" ixy="0" ixz="0" iyy="8e-06" iyz="0" izz="8e-06"/></inertial>
    <visual><geometry><sphere radius="0.02"/></geometry></visual>
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
  <joint name="HR_hip" type="revolute">
    <parent link="base"/><child link="HR_thigh"/>
    <origin xyz="-0.22 -0.18 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="18" velocity="25"/>
  </joint>
  <link name="HR_thigh">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.45"/>
      <inertia ixx="0.00240375" ixy="0" ixz="0" iyy="0.00240375" iyz="0" izz="0.00012"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.04 0.04 0.21"/></geometry></collision>
  </link>
  <joint name="HR_knee" type="revolute">
    <parent link="HR_thigh"/><child link="HR_shank"/>
    <origin xyz="0 0 -0.25"/><axis xyz="0 1 0"/>
    <limit lower="0.05" upper="2.8" effort="18" velocity="25"/>
  </joint>
  <link name="HR_shank">
    <inertial><origin xyz="0 0 -0.125"/><mass value="0.25"/>
      <inertia ixx="0.00132083" ixy="0" ixz="0" iyy="0.00132083" iyz="0" izz="3.75e-05"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.25"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><box size="0.03 0.03 0.19"/></geometry></collision>
  </link>
  <joint name="HR_foot_fixed" type="fixed">
    <parent link="HR_shank"/><child link="HR_foot"/>
    <origin xyz="0 0 -0.25"/>
  </joint>
  <link name="HR_foot">
    <inertial><origin xyz="0 0 0"/><mass value="0.05"/>
      <inertia ixx="8e-06" ixy="0" ixz="0" iyy="8e-06" iyz="0" izz="8e-06"/></inertial>
    <visual><geometry><sphere radius="0.02"/></geometry></visual>
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
</robot>
