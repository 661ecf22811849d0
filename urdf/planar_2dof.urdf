<?xml version="1.0"?>
<!--
  The paper's 2-DOF planar arm (SPEC.md section 1). This file is the only place
  the arm's parameters live: link lengths (joint and frame origins), masses,
  inertias (uniform slender rods, m l^2 / 12 about the centre of mass), joint
  viscous damping (N m s / rad) and effort limits (N m).

  ixx, the inertia about a rod's own axis, is 1e-6 kg m^2 (a rod of about 1 mm
  radius) rather than the ideal rod's 0: the arm never turns about x, so the
  planar dynamics do not depend on it, and every rigid-body engine (MuJoCo
  included) needs an inertia with positive principal moments.

  Both joints turn about z; the arm moves in the x-y plane with y up. Pinocchio's
  gravity is set to -y by fpctl.model. The frame "ee" sits at the tip of link 2.
-->
<robot name="planar_2dof">
  <link name="base_link"/>

  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <!-- slender rod along x: I = m l^2 / 12 = 2.0 * 0.5^2 / 12 about y and z -->
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.041666666666666664" iyz="0" izz="0.041666666666666664"/>
    </inertial>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <!-- I = 1.5 * 0.4^2 / 12 -->
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>

  <link name="ee"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="40.0" velocity="30.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="20.0" velocity="30.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>

  <joint name="ee_fixed" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>
</robot>
