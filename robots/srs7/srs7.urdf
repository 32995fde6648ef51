<?xml version="1.0"?>
<!-- srs7: a 7-DoF human-arm-like arm (spherical shoulder, elbow, spherical wrist), joint axes
     z-y-z-y-z-y-z, link offsets 0.34 (base-shoulder), 0.40 (shoulder-elbow), 0.40 (elbow-wrist)
     and 0.126 m (wrist-flange). Limits +-170/+-120 deg alternating, +-175 deg on joint 7;
     velocity limits of a 7 kg-payload arm of this size (98..180 deg/s). Primitive geometry only.
     Inertias (for the acceleration level and the MuJoCo plant, issue 17): each link a uniform
     cylinder or sphere of its visual's size, 0.6..4 kg, 13.6 kg in all. -->
<robot name="srs7">
  <material name="shell"><color rgba="0.88 0.88 0.9 1"/></material>
  <material name="joint"><color rgba="0.95 0.5 0.1 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <link name="base_link"><visual><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.12" length="0.04"/></geometry><material name="dark"/></visual></link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/><origin xyz="0 0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="1.710423" effort="100"/>
  </joint>
  <link name="link1"><inertial><origin xyz="0 0 0.17"/><mass value="4"/><inertia ixx="0.0336" iyy="0.0336" izz="0.0072" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 0.17"/><geometry><cylinder radius="0.06" length="0.30"/></geometry><material name="shell"/></visual></link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0 0 0.34"/><axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="1.710423" effort="100"/>
  </joint>
  <link name="link2"><inertial><origin xyz="0 0 0"/><mass value="1.2"/><inertia ixx="0.0027" iyy="0.0027" izz="0.0027" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.075"/></geometry><material name="joint"/></visual></link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0 0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="1.745329" effort="100"/>
  </joint>
  <link name="link3"><inertial><origin xyz="0 0 0.2"/><mass value="3.5"/><inertia ixx="0.0288969" iyy="0.0288969" izz="0.00529375" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 0.20"/><geometry><cylinder radius="0.055" length="0.30"/></geometry><material name="shell"/></visual></link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="2.268928" effort="100"/>
  </joint>
  <link name="link4"><inertial><origin xyz="0 0 0"/><mass value="1"/><inertia ixx="0.00196" iyy="0.00196" izz="0.00196" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.07"/></geometry><material name="joint"/></visual></link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/><origin xyz="0 0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="2.443461" effort="100"/>
  </joint>
  <link name="link5"><inertial><origin xyz="0 0 0.2"/><mass value="2.5"/><inertia ixx="0.0203125" iyy="0.0203125" izz="0.003125" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 0.20"/><geometry><cylinder radius="0.05" length="0.30"/></geometry><material name="shell"/></visual></link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="3.141593" effort="100"/>
  </joint>
  <link name="link6"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.001152" iyy="0.001152" izz="0.001152" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.06"/></geometry><material name="joint"/></visual></link>
  <joint name="joint7" type="revolute">
    <parent link="link6"/><child link="link7"/><origin xyz="0 0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-3.054326" upper="3.054326" velocity="3.141593" effort="100"/>
  </joint>
  <link name="link7"><inertial><origin xyz="0 0 0.07"/><mass value="0.6"/><inertia ixx="0.00080375" iyy="0.00080375" izz="0.0006075" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 0.07"/><geometry><cylinder radius="0.045" length="0.10"/></geometry><material name="dark"/></visual></link>
  <joint name="shoulder_frame" type="fixed"><parent link="link2"/><child link="shoulder"/><origin xyz="0 0 0"/></joint>
  <link name="shoulder"/>
  <joint name="elbow_frame" type="fixed"><parent link="link4"/><child link="elbow"/><origin xyz="0 0 0"/></joint>
  <link name="elbow"/>
  <joint name="wrist_frame" type="fixed"><parent link="link6"/><child link="wrist"/><origin xyz="0 0 0"/></joint>
  <link name="wrist"/>
  <joint name="flange_joint" type="fixed"><parent link="link7"/><child link="flange"/><origin xyz="0 0 0.126"/></joint>
  <link name="flange"><visual><origin xyz="0 0 -0.005"/><geometry><box size="0.03 0.08 0.01"/></geometry><material name="joint"/></visual></link>
</robot>
