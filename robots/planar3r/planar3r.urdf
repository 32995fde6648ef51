<?xml version="1.0"?>
<!-- Three unit links in the x0-y0 plane: redundant (n = 3) for a 2-D position task (m = 2). -->
<robot name="planar3r">
  <material name="link"><color rgba="0.25 0.65 0.45 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base"><visual><geometry><cylinder radius="0.08" length="0.05"/></geometry><material name="joint"/></visual></link>
  <joint name="theta1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.0" effort="10"/>
  </joint>
  <link name="link1">
    <visual><origin xyz="0.5 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="1.0"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.07"/></geometry><material name="joint"/></visual>
  </link>
  <joint name="theta2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="1.0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="10"/>
  </joint>
  <link name="link2">
    <visual><origin xyz="0.5 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="1.0"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.06"/></geometry><material name="joint"/></visual>
  </link>
  <joint name="theta3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="1.0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="10"/>
  </joint>
  <link name="link3">
    <visual><origin xyz="0.5 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="1.0"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.06"/></geometry><material name="joint"/></visual>
  </link>
  <joint name="tip_joint" type="fixed"><parent link="link3"/><child link="tip"/><origin xyz="1.0 0 0"/></joint>
  <link name="tip"><visual><geometry><sphere radius="0.05"/></geometry><material name="joint"/></visual></link>
</robot>
