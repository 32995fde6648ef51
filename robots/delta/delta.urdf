<?xml version="1.0"?>
<!-- A Delta parallel robot in the notation of R. L. Williams II ("The Delta Parallel Robot:
     Kinematics Solutions"): fixed triangle side f = 0.4, moving triangle side e = 0.1, upper
     arm rf = 0.15, forearm re = 0.4 (m). Base frame at the fixed triangle's centre, z up;
     arm 1's motor axis along x at y = -f/(2 sqrt 3), arms 2 and 3 turned by +120 and -120 deg
     about z; a motor angle is 0 with its upper arm horizontal, pointing outward, positive
     with the elbow below the base plane. Each parallelogram forearm is one rod from a
     universal joint at the elbow to its wrist point, closed on the moving platform by a
     point closure (robot.toml); the parallelograms keep the platform from turning, so the
     platform hangs from the base by three passive slides x, y, z (no rotation). qpik's own
     model. -->
<robot name="delta">
  <material name="base"><color rgba="0.4 0.4 0.45 1"/></material>
  <material name="motor"><color rgba="0.15 0.45 0.8 1"/></material>
  <material name="link"><color rgba="0.85 0.55 0.15 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.25 1"/></material>
  <link name="base"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.000833333" iyy="0.000833333" izz="0.000833333" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.1455" length="0.02"/></geometry><material name="base"/></visual></link>
  <link name="slide_x"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="slide_y"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="effector"><inertial><origin xyz="0 0 0"/><mass value="0.05"/><inertia ixx="4.16667e-05" iyy="4.16667e-05" izz="4.16667e-05" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><cylinder radius="0.03887" length="0.01"/></geometry><material name="link"/></visual></link>
  <joint name="slide_x" type="prismatic"><parent link="base"/><child link="slide_x"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="10" velocity="2"/></joint>
  <joint name="slide_y" type="prismatic"><parent link="slide_x"/><child link="slide_y"/><axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="10" velocity="2"/></joint>
  <joint name="slide_z" type="prismatic"><parent link="slide_y"/><child link="effector"/><axis xyz="0 0 1"/><limit lower="-0.7" upper="0.0" effort="10" velocity="2"/></joint>
  <link name="upper_1"><inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001875" iyy="0.0001875" izz="0.0001875" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.075 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.01" length="0.15"/></geometry><material name="motor"/></visual><visual><geometry><sphere radius="0.016"/></geometry><material name="joint"/></visual></link>
  <link name="elbow_1"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="forearm_1"><inertial><origin xyz="0 0 0"/><mass value="0.05"/><inertia ixx="0.000666667" iyy="0.000666667" izz="0.000666667" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.2 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.006" length="0.4"/></geometry><material name="link"/></visual></link>
  <link name="wrist_1"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="platform_1"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.01"/></geometry><material name="joint"/></visual></link>
  <joint name="motor_1" type="revolute"><parent link="base"/><child link="upper_1"/><origin xyz="0 -0.115470053838 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.8" upper="1.8" effort="10" velocity="4"/></joint>
  <joint name="elbow_1_a" type="revolute"><parent link="upper_1"/><child link="elbow_1"/><origin xyz="0 -0.15 0"/><axis xyz="1 0 0"/><limit lower="-3.1416" upper="3.1416" effort="10" velocity="6"/></joint>
  <joint name="elbow_1_b" type="revolute"><parent link="elbow_1"/><child link="forearm_1"/><axis xyz="0 0 1"/><limit lower="-1.2" upper="1.2" effort="10" velocity="6"/></joint>
  <joint name="wrist_1_joint" type="fixed"><parent link="forearm_1"/><child link="wrist_1"/><origin xyz="0 -0.4 0"/></joint>
  <joint name="platform_1_joint" type="fixed"><parent link="effector"/><child link="platform_1"/><origin xyz="0 -0.0288675134595 0"/></joint>
  <link name="upper_2"><inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001875" iyy="0.0001875" izz="0.0001875" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.075 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.01" length="0.15"/></geometry><material name="motor"/></visual><visual><geometry><sphere radius="0.016"/></geometry><material name="joint"/></visual></link>
  <link name="elbow_2"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="forearm_2"><inertial><origin xyz="0 0 0"/><mass value="0.05"/><inertia ixx="0.000666667" iyy="0.000666667" izz="0.000666667" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.2 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.006" length="0.4"/></geometry><material name="link"/></visual></link>
  <link name="wrist_2"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="platform_2"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.01"/></geometry><material name="joint"/></visual></link>
  <joint name="motor_2" type="revolute"><parent link="base"/><child link="upper_2"/><origin xyz="0.1 0.057735026919 0" rpy="0 0 2.0943951023932"/><axis xyz="1 0 0"/><limit lower="-0.8" upper="1.8" effort="10" velocity="4"/></joint>
  <joint name="elbow_2_a" type="revolute"><parent link="upper_2"/><child link="elbow_2"/><origin xyz="0 -0.15 0"/><axis xyz="1 0 0"/><limit lower="-3.1416" upper="3.1416" effort="10" velocity="6"/></joint>
  <joint name="elbow_2_b" type="revolute"><parent link="elbow_2"/><child link="forearm_2"/><axis xyz="0 0 1"/><limit lower="-1.2" upper="1.2" effort="10" velocity="6"/></joint>
  <joint name="wrist_2_joint" type="fixed"><parent link="forearm_2"/><child link="wrist_2"/><origin xyz="0 -0.4 0"/></joint>
  <joint name="platform_2_joint" type="fixed"><parent link="effector"/><child link="platform_2"/><origin xyz="0.025 0.0144337567297 0"/></joint>
  <link name="upper_3"><inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001875" iyy="0.0001875" izz="0.0001875" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.075 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.01" length="0.15"/></geometry><material name="motor"/></visual><visual><geometry><sphere radius="0.016"/></geometry><material name="joint"/></visual></link>
  <link name="elbow_3"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.014"/></geometry><material name="joint"/></visual></link>
  <link name="forearm_3"><inertial><origin xyz="0 0 0"/><mass value="0.05"/><inertia ixx="0.000666667" iyy="0.000666667" izz="0.000666667" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 -0.2 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.006" length="0.4"/></geometry><material name="link"/></visual></link>
  <link name="wrist_3"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="platform_3"><inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="1e-06" iyy="1e-06" izz="1e-06" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry><sphere radius="0.01"/></geometry><material name="joint"/></visual></link>
  <joint name="motor_3" type="revolute"><parent link="base"/><child link="upper_3"/><origin xyz="-0.1 0.057735026919 0" rpy="0 0 -2.0943951023932"/><axis xyz="1 0 0"/><limit lower="-0.8" upper="1.8" effort="10" velocity="4"/></joint>
  <joint name="elbow_3_a" type="revolute"><parent link="upper_3"/><child link="elbow_3"/><origin xyz="0 -0.15 0"/><axis xyz="1 0 0"/><limit lower="-3.1416" upper="3.1416" effort="10" velocity="6"/></joint>
  <joint name="elbow_3_b" type="revolute"><parent link="elbow_3"/><child link="forearm_3"/><axis xyz="0 0 1"/><limit lower="-1.2" upper="1.2" effort="10" velocity="6"/></joint>
  <joint name="wrist_3_joint" type="fixed"><parent link="forearm_3"/><child link="wrist_3"/><origin xyz="0 -0.4 0"/></joint>
  <joint name="platform_3_joint" type="fixed"><parent link="effector"/><child link="platform_3"/><origin xyz="-0.025 0.0144337567297 0"/></joint>
</robot>
