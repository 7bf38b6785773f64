<?xml version="1.0"?>
<!--
  A 7-DoF test arm for casadi_calib with a two-finger prismatic gripper (9 coordinates). It is
  not a real robot: it exercises every joint form Pinocchio makes of a URDF.
    joint1 revolute z (RZ), joint2 revolute y (RY), joint3 revolute about the unaligned axis
    (0.3, 0.5, 0.81)/|.| (RevoluteUnaligned), joint4 continuous x (RUBX), joint5 revolute
    about -y (RevoluteUnaligned: Pinocchio has no negative aligned joints), joint6 continuous
    about (0.6, 0, -0.8) (RevoluteUnboundedUnaligned), joint7 revolute x (RX),
    finger_left prismatic y (PY), finger_right prismatic about (0.1, -1, 0.2)/|.|
    (PrismaticUnaligned); hand_joint and tool_joint are fixed.
  Kinematics only: no inertias or meshes.
-->
<robot name="arm7_prismatic">
  <link name="base_link"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <link name="link7"/>
  <link name="hand"/>
  <link name="finger_left"/>
  <link name="finger_right"/>
  <link name="tool"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="87" velocity="2.2"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.01 0 0.05" rpy="0.1 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="1.8" effort="87" velocity="2.2"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 -0.02 0.316" rpy="0 0.2 -0.3"/>
    <axis xyz="0.3 0.5 0.81"/>
    <limit lower="-2.9" upper="2.9" effort="87" velocity="2.2"/>
  </joint>
  <joint name="joint4" type="continuous">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.0825 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="1 0 0"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0.25"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.9" upper="2.9" effort="12" velocity="2.6"/>
  </joint>
  <joint name="joint6" type="continuous">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0.03 0.12" rpy="0.05 -0.4 0.7"/>
    <axis xyz="0.6 0 -0.8"/>
  </joint>
  <joint name="joint7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.9" upper="2.9" effort="12" velocity="2.6"/>
  </joint>
  <joint name="hand_joint" type="fixed">
    <parent link="link7"/><child link="hand"/>
    <origin xyz="0 0 0.107" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="finger_left" type="prismatic">
    <parent link="hand"/><child link="finger_left"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <joint name="finger_right" type="prismatic">
    <parent link="hand"/><child link="finger_right"/>
    <origin xyz="0 0 0.0584" rpy="0 0 3.141592653589793"/>
    <axis xyz="0.1 -1 0.2"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="hand"/><child link="tool"/>
    <origin xyz="0 0 0.1034" rpy="0 0.1 0"/>
  </joint>
</robot>
