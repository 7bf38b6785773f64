<?xml version="1.0"?>
<!--
  A mobile manipulator for casadi_calib: a mobile base {b} (`base_link`) carrying the UR10 of
  ur10.urdf (same DH-derived chain; see there) mounted at {a} (`arm_base`, fixed joint
  `arm_mount`), flange {e} (`ee`) and a tool {t} (`tool`, fixed joint `tool_joint`), so that
    T_wt = T_wb(q_b) @ T_ba @ T_ae(q_a) @ T_et.
  The URDF's root is `base_link`, as on a real robot whose odometry, not its URDF, moves the
  base: the base motion T_wb(q_b) is added when loading, as a planar joint or as the composite
  PX + PY + RZ, from this one file (casadi_calib.robot.model.load_urdf(path, root_joint="planar" or
  "xy_yaw")). The mount and tool poses are nominal values of the kind a calibration starts from.
  Kinematics only: no inertias or meshes.
-->
<robot name="mobile_ur10">
  <link name="base_link"/>
  <joint name="arm_mount" type="fixed">
    <parent link="base_link"/><child link="arm_base"/>
    <origin xyz="0.3 -0.05 0.55" rpy="0 0 1.5707963267948966"/>
  </joint>
  <link name="arm_base"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="ee"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="arm_base"/><child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330" velocity="2.094"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.1273" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330" velocity="2.094"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.612 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.142"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.5723 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.142"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0 0.163941" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.142"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.1157" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.142"/>
  </joint>
  <joint name="ee_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="ee"/>
    <origin xyz="0 0 0.0922" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="ee"/><child link="tool"/>
    <origin xyz="0 0.02 0.18" rpy="0 0 0"/>
  </joint>
</robot>
