<?xml version="1.0"?>
<!-- Mitsubishi PA10-7C class arm on a mobile base, for safetyd and its simulator.
     Kinematics from the PA10 DH table: d1 = 0.317, d3 = 0.45, d5 = 0.48, d7 = 0.07 m with
     alternating +-90 deg twists, written here as joint axes z, y, z, y, z, y, z (the same chain).
     Joint ranges and speeds from the PA10-7C data sheet.  Collision shapes are capsules
     (pybullet extension <capsule radius length/>, axis = link z), read by safetyd.arm_model too.
     The arm base sits on top of the mobile base, 0.40 m above the floor. -->
<robot name="pa10">
  <material name="base"><color rgba="0.25 0.27 0.32 1"/></material>
  <link name="base">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.20"/><geometry><box size="0.90 0.50 0.40"/></geometry><material name="base"/></visual>
    <collision><origin xyz="0 0 0.20"/><geometry><box size="0.90 0.50 0.40"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="s1"/>
    <origin xyz="0 0 0.400" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.089233" upper="3.089233" effort="200" velocity="1.0"/>
  </joint>
  <link name="s1">
    <inertial><origin xyz="0 0 0.1585"/><mass value="8.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.1585"/><geometry><capsule radius="0.085" length="0.3170"/></geometry><material name="m_s1"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.1585"/><geometry><capsule radius="0.085" length="0.3170"/></geometry></collision>
  </link>
  <joint name="j2" type="revolute">
    <parent link="s1"/><child link="s2"/>
    <origin xyz="0 0 0.317" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.588250" upper="1.588250" effort="200" velocity="1.0"/>
  </joint>
  <link name="s2">
    <inertial><origin xyz="0 0 0.1000"/><mass value="7.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.1000"/><geometry><capsule radius="0.075" length="0.2000"/></geometry><material name="m_s2"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.1000"/><geometry><capsule radius="0.075" length="0.2000"/></geometry></collision>
  </link>
  <joint name="j3" type="revolute">
    <parent link="s2"/><child link="s3"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.036873" upper="3.036873" effort="200" velocity="2.0"/>
  </joint>
  <link name="s3">
    <inertial><origin xyz="0 0 0.1250"/><mass value="6.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.1250"/><geometry><capsule radius="0.07" length="0.2500"/></geometry><material name="m_s3"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.1250"/><geometry><capsule radius="0.07" length="0.2500"/></geometry></collision>
  </link>
  <joint name="j4" type="revolute">
    <parent link="s3"/><child link="e1"/>
    <origin xyz="0 0 0.250" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.391101" upper="2.391101" effort="200" velocity="2.0"/>
  </joint>
  <link name="e1">
    <inertial><origin xyz="0 0 0.1100"/><mass value="5.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.1100"/><geometry><capsule radius="0.065" length="0.2200"/></geometry><material name="m_e1"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.1100"/><geometry><capsule radius="0.065" length="0.2200"/></geometry></collision>
  </link>
  <joint name="j5" type="revolute">
    <parent link="e1"/><child link="e2"/>
    <origin xyz="0 0 0.220" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-4.450590" upper="4.450590" effort="200" velocity="6.28"/>
  </joint>
  <link name="e2">
    <inertial><origin xyz="0 0 0.1300"/><mass value="4.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.1300"/><geometry><capsule radius="0.06" length="0.2600"/></geometry><material name="m_e2"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.1300"/><geometry><capsule radius="0.06" length="0.2600"/></geometry></collision>
  </link>
  <joint name="j6" type="revolute">
    <parent link="e2"/><child link="w1"/>
    <origin xyz="0 0 0.260" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.879793" upper="2.879793" effort="200" velocity="6.28"/>
  </joint>
  <link name="w1">
    <inertial><origin xyz="0 0 0.0350"/><mass value="3.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.0350"/><geometry><capsule radius="0.055" length="0.0010"/></geometry><material name="m_w1"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0.0350"/><geometry><capsule radius="0.055" length="0.0700"/></geometry></collision>
  </link>
  <joint name="j7" type="revolute">
    <parent link="w1"/><child link="w2"/>
    <origin xyz="0 0 0.070" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-4.712389" upper="4.712389" effort="200" velocity="6.28"/>
  </joint>
  <link name="w2">
    <inertial><origin xyz="0 0 0.0700"/><mass value="2.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 0.0700"/><geometry><capsule radius="0.045" length="0.1400"/></geometry><material name="m_w2"><color rgba="0.3 0.3 0.35 1"/></material></visual>
    <collision><origin xyz="0 0 0.0700"/><geometry><capsule radius="0.045" length="0.1400"/></geometry></collision>
  </link>
  <joint name="tool_joint" type="fixed"><parent link="w2"/><child link="tool"/><origin xyz="0 0 0.14"/></joint>
  <link name="tool">
    <inertial><mass value="0.1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="mark0_joint" type="fixed"><parent link="tool"/><child link="mark0"/><origin xyz="0.0 0.0 0.03"/></joint>
  <link name="mark0">
    <inertial><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="m_mark0"><color rgba="0 1 0 1"/></material></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="mark1_joint" type="fixed"><parent link="tool"/><child link="mark1"/><origin xyz="0.07 0.0 -0.04"/></joint>
  <link name="mark1">
    <inertial><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="m_mark1"><color rgba="1 0 1 1"/></material></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="mark2_joint" type="fixed"><parent link="tool"/><child link="mark2"/><origin xyz="-0.07 0.0 -0.04"/></joint>
  <link name="mark2">
    <inertial><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="m_mark2"><color rgba="0 1 1 1"/></material></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="mark3_joint" type="fixed"><parent link="tool"/><child link="mark3"/><origin xyz="0.0 0.07 -0.07"/></joint>
  <link name="mark3">
    <inertial><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="m_mark3"><color rgba="1 1 0 1"/></material></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="mark4_joint" type="fixed"><parent link="tool"/><child link="mark4"/><origin xyz="0.0 -0.07 -0.1"/></joint>
  <link name="mark4">
    <inertial><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="m_mark4"><color rgba="0 0 1 1"/></material></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
</robot>
