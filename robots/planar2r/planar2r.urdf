<?xml version="1.0"?>
<!-- Figure 3-1 / Example 3-2: two revolute joints about z, links l1 = l2 = 1.0 m. -->
<robot name="planar2r">
  <material name="link"><color rgba="0.25 0.45 0.85 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base"><visual><geometry><cylinder radius="0.08" length="0.05"/></geometry><material name="joint"/></visual></link>
  <joint name="theta1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.0" effort="10"/>
  </joint>
  <link name="link1">
    <visual><origin xyz="0.5 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="1.0"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.07"/></geometry><material name="joint"/></visual>
  </link>
  <joint name="theta2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="1.0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.0" effort="10"/>
  </joint>
  <link name="link2">
    <visual><origin xyz="0.5 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="1.0"/></geometry><material name="link"/></visual>
    <visual><geometry><sphere radius="0.06"/></geometry><material name="joint"/></visual>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/><child link="tip"/><origin xyz="1.0 0 0"/>
  </joint>
  <link name="tip"><visual><geometry><sphere radius="0.05"/></geometry><material name="joint"/></visual></link>
</robot>
