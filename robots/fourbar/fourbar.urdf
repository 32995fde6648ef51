<?xml version="1.0"?>
<!-- A planar four-bar linkage (crank-rocker), cut open at the coupler-rocker pin:
     ground d = 0.25, crank a = 0.1, coupler b = 0.3, rocker c = 0.2 (m); the loop is closed by
     robot.toml's [[closures]]. qpik's own model. -->
<robot name="fourbar">
  <material name="link"><color rgba="0.85 0.55 0.15 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.25 1"/></material>
  <material name="ground"><color rgba="0.4 0.4 0.45 1"/></material>
  <material name="crank"><color rgba="0.15 0.45 0.8 1"/></material>
  <link name="ground">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 -0.02" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.25"/></geometry><material name="ground"/></visual>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.025" length="0.02"/></geometry><material name="ground"/></visual>
    <visual><origin xyz="0.25 0 -0.01"/><geometry><cylinder radius="0.025" length="0.02"/></geometry><material name="ground"/></visual>
  </link>
  <link name="crank_link">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.1"/><inertia ixx="1e-5" iyy="8.33333e-05" izz="8.33333e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.05 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.012" length="0.1"/></geometry><material name="crank"/></visual>
    <visual><geometry><sphere radius="0.0192"/></geometry><material name="joint"/></visual>
  </link>
  <link name="coupler_link">
    <inertial><origin xyz="0.15 0 0"/><mass value="0.1"/><inertia ixx="1e-5" iyy="0.00075" izz="0.00075" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.15 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.012" length="0.3"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.0192"/></geometry><material name="joint"/></visual>
  </link>
  <link name="coupler_tip">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="rocker_link">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.1"/><inertia ixx="1e-5" iyy="0.000333333" izz="0.000333333" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.012" length="0.2"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.0192"/></geometry><material name="joint"/></visual>
  </link>
  <link name="rocker_tip">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="crank" type="revolute">
    <parent link="ground"/><child link="crank_link"/>
    <origin xyz="0.0 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.5664" upper="12.5664" effort="5" velocity="3"/>
  </joint>
  <joint name="coupler" type="revolute">
    <parent link="crank_link"/><child link="coupler_link"/>
    <origin xyz="0.1 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.5664" upper="12.5664" effort="5" velocity="3"/>
  </joint>
  <joint name="coupler_tip_joint" type="fixed">
    <parent link="coupler_link"/><child link="coupler_tip"/>
    <origin xyz="0.3 0 0.0"/>
  </joint>
  <joint name="rocker" type="revolute">
    <parent link="ground"/><child link="rocker_link"/>
    <origin xyz="0.25 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="5" velocity="3"/>
  </joint>
  <joint name="rocker_tip_joint" type="fixed">
    <parent link="rocker_link"/><child link="rocker_tip"/>
    <origin xyz="0.2 0 0.0"/>
  </joint>
</robot>
