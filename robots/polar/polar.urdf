<?xml version="1.0"?>
<!-- Example 3-1 / Figure 3-5, the chapter's conventions exactly:
     theta1 revolute about z0; theta2 revolute about b1 = [-s1, c1, 0] (the y axis after
     theta1) at height l0 = 0.5, measured from the vertical so that b2 = [c1 s2, s1 s2, c2];
     d3 prismatic along b2 with the end effector at r_{1,e} = d3 b2. -->
<robot name="polar">
  <material name="link"><color rgba="0.85 0.55 0.2 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base">
    <visual><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry><material name="link"/></visual>
  </link>
  <joint name="theta1" type="revolute">
    <parent link="base"/><child link="turret"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="2.0" effort="10"/>
  </joint>
  <link name="turret"><visual><origin xyz="0 0 0.5"/><geometry><sphere radius="0.08"/></geometry><material name="joint"/></visual></link>
  <joint name="theta2" type="revolute">
    <parent link="turret"/><child link="boom"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" velocity="2.0" effort="10"/>
  </joint>
  <link name="boom"><visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.05" length="0.4"/></geometry><material name="link"/></visual></link>
  <joint name="d3" type="prismatic">
    <parent link="boom"/><child link="slider"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0.1" upper="1.0" velocity="0.5" effort="10"/>
  </joint>
  <link name="slider"><visual><origin xyz="0 0 -0.15"/><geometry><cylinder radius="0.03" length="0.3"/></geometry><material name="joint"/></visual></link>
  <joint name="tip_joint" type="fixed"><parent link="slider"/><child link="tip"/><origin xyz="0 0 0"/></joint>
  <link name="tip"><visual><geometry><sphere radius="0.04"/></geometry><material name="joint"/></visual></link>
</robot>
