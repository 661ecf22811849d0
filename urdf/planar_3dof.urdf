<?xml version="1.0"?>
<!--
  A redundant planar arm of three links for the same task: about the 2-link
  arm's reach (0.35 + 0.30 + 0.25 = 0.90 m, as 0.5 + 0.4) and mass (3.5 kg in
  all, as 2.0 + 1.5), lighter and weaker towards the tip. Each link is a uniform
  slender rod (centre of mass at mid-length, m l^2 / 12 about it; ixx 1e-6 kg m^2,
  a rod of about 1 mm radius, so that every engine accepts the inertia), joint
  viscous damping 0.5 N m s / rad, effort limits 40, 25 and 12 N m (the 2-link
  arm's shoulder and a little more at the elbow, for the longer lever of three
  links). Joints about z, the arm moves in the x-y plane with y up; the frame
  "ee" is at the tip of link 3. fpctl chose these numbers; they are not the
  paper's (its arm has two links).
-->
<robot name="planar_3dof">
  <link name="base_link"/>

  <link name="link1">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <!-- I = 1.5 * 0.35^2 / 12 -->
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.015312499999999998" iyz="0" izz="0.015312499999999998"/>
    </inertial>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <!-- I = 1.2 * 0.3^2 / 12 -->
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.009" iyz="0" izz="0.009"/>
    </inertial>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <!-- I = 0.8 * 0.25^2 / 12 -->
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.004166666666666667" iyz="0" izz="0.004166666666666667"/>
    </inertial>
  </link>

  <link name="ee"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="40" velocity="30.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="25" velocity="30.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="12" velocity="30.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>

  <joint name="ee_fixed" type="fixed">
    <parent link="link3"/>
    <child link="ee"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
</robot>
