<?xml version="1.0"?>
<!-- A planar five-bar parallel robot, cut open at the end effector: motors at A1 = (-d/2, 0)
     and A2 = (d/2, 0), d = 0.2; proximal links a = 0.15, distal links b = 0.2 (m); the two distal
     links meet at the end effector, closed by robot.toml's [[closures]]. Joint angles
     counter-clockwise about +z, a motor's from the base line (+x). qpik's own model. -->
<robot name="fivebar">
  <material name="base"><color rgba="0.4 0.4 0.45 1"/></material>
  <material name="motor"><color rgba="0.15 0.45 0.8 1"/></material>
  <material name="link"><color rgba="0.85 0.55 0.15 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.25 1"/></material>
  <link name="base"><inertial><mass value="1.0"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 -0.02" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.2"/></geometry><material name="base"/></visual></link>
  <link name="proximal_1"><inertial><origin xyz="0.075 0 0"/><mass value="0.1"/><inertia ixx="1e-6" iyy="0.0001875" izz="0.0001875" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0.075 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.15"/></geometry><material name="motor"/></visual><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="distal_1"><inertial><origin xyz="0.1 0 0"/><mass value="0.1"/><inertia ixx="1e-6" iyy="0.000333333" izz="0.000333333" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0.1 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.2"/></geometry><material name="link"/></visual><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="effector"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="motor_1" type="revolute"><parent link="base"/><child link="proximal_1"/><origin xyz="-0.1 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="6.2832" effort="5" velocity="4"/></joint>
  <joint name="elbow_1" type="revolute"><parent link="proximal_1"/><child link="distal_1"/><origin xyz="0.15 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="3.1416" effort="5" velocity="6"/></joint>
  <joint name="effector_joint" type="fixed"><parent link="distal_1"/><child link="effector"/><origin xyz="0.2 0 0"/></joint>
  <link name="proximal_2"><inertial><origin xyz="0.075 0 0"/><mass value="0.1"/><inertia ixx="1e-6" iyy="0.0001875" izz="0.0001875" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0.075 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.15"/></geometry><material name="motor"/></visual><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="distal_2"><inertial><origin xyz="0.1 0 0"/><mass value="0.1"/><inertia ixx="1e-6" iyy="0.000333333" izz="0.000333333" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0.1 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.008" length="0.2"/></geometry><material name="link"/></visual><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="tip_2"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="motor_2" type="revolute"><parent link="base"/><child link="proximal_2"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="6.2832" effort="5" velocity="4"/></joint>
  <joint name="elbow_2" type="revolute"><parent link="proximal_2"/><child link="distal_2"/><origin xyz="0.15 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="3.1416" effort="5" velocity="6"/></joint>
  <joint name="tip_2_joint" type="fixed"><parent link="distal_2"/><child link="tip_2"/><origin xyz="0.2 0 0"/></joint>
</robot>
