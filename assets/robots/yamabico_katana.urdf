<?xml version="1.0"?>
<!--
  graspbed's default mobile manipulator, modelled on the paper's robot:
  a "Yamabico"-like differential-drive base (0.40 m across) with a Hokuyo
  URG-04LX-like laser on the front of its top plate, a 5-DOF arm after the
  Neuronics Katana (base yaw, shoulder pitch, elbow pitch, wrist pitch, wrist
  roll; about 0.6 m reach from the shoulder) and a parallel-jaw gripper whose
  fingers carry compliant pads (prismatic pad joints, 5 mm travel).

  Conventions graspbed relies on (see README "Bring your own robot"):
  * the root link is the base; its frame is on the floor, x forward, z up;
  * arm joints are the revolute joints on the path root -> `tcp`;
  * `tcp` is midway between the pad faces: +z approach, +y towards the left finger;
  * finger joints are prismatic, 0 = pad faces meet at the tcp, opening
    width = q_left + q_right; pad joints are prismatic, 0 = uncompressed,
    positive = compressed towards the finger;
  * `wrist_camera` is an optical frame: +z viewing direction, +x right, +y down;
  * `laser` is the scan frame: scan plane = its x-y plane, x = beam at 0 deg.
-->
<robot name="yamabico_katana">
  <!-- Render colours (linear RGB). -->
  <material name="base_blue"><color rgba="0.10 0.16 0.32 1"/></material>
  <material name="sensor_black"><color rgba="0.04 0.04 0.045 1"/></material>
  <material name="arm_silver"><color rgba="0.62 0.64 0.68 1"/></material>
  <material name="joint_orange"><color rgba="0.80 0.30 0.05 1"/></material>
  <material name="finger_grey"><color rgba="0.18 0.18 0.20 1"/></material>
  <material name="pad_rubber"><color rgba="0.35 0.06 0.04 1"/></material>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.15"/><mass value="20.0"/>
      <inertia ixx="0.4" iyy="0.4" izz="0.4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.165"/><geometry><box size="0.40 0.40 0.27"/></geometry><material name="base_blue"/></visual>
    <collision><origin xyz="0 0 0.165"/><geometry><box size="0.40 0.40 0.27"/></geometry></collision>
  </link>

  <link name="laser">
    <inertial><mass value="0.16"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="sensor_black"/></visual>
    <collision><geometry><cylinder radius="0.025" length="0.04"/></geometry></collision>
  </link>
  <joint name="laser_mount" type="fixed">
    <parent link="base_link"/><child link="laser"/>
    <origin xyz="0.17 0 0.32" rpy="0 0 0"/>
  </joint>

  <link name="link1">
    <inertial><origin xyz="0 0 0.08"/><mass value="1.0"/>
      <inertia ixx="3e-3" iyy="3e-3" izz="2e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.08"/><geometry><cylinder radius="0.05" length="0.16"/></geometry><material name="joint_orange"/></visual>
    <collision><origin xyz="0 0 0.08"/><geometry><cylinder radius="0.05" length="0.16"/></geometry></collision>
  </link>
  <joint name="arm_yaw" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0.08 0 0.30"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="20" velocity="1.5"/>
  </joint>

  <link name="link2">
    <inertial><origin xyz="0 0 0.12"/><mass value="0.8"/>
      <inertia ixx="4e-3" iyy="4e-3" izz="4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.12"/><geometry><box size="0.05 0.05 0.24"/></geometry><material name="arm_silver"/></visual>
    <collision><origin xyz="0 0 0.13"/><geometry><box size="0.05 0.05 0.20"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.20"/><axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="2.1" effort="20" velocity="1.5"/>
  </joint>

  <link name="link3">
    <inertial><origin xyz="0 0 0.11"/><mass value="0.6"/>
      <inertia ixx="2.5e-3" iyy="2.5e-3" izz="2.5e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.11"/><geometry><box size="0.045 0.045 0.22"/></geometry><material name="arm_silver"/></visual>
    <collision><origin xyz="0 0 0.115"/><geometry><box size="0.045 0.045 0.17"/></geometry></collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.24"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="15" velocity="1.5"/>
  </joint>

  <link name="link4">
    <inertial><origin xyz="0 0 0.025"/><mass value="0.3"/>
      <inertia ixx="2e-4" iyy="2e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.025"/><geometry><box size="0.04 0.04 0.05"/></geometry><material name="joint_orange"/></visual>
  </link>
  <joint name="wrist_pitch" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.22"/><axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="2.1" effort="10" velocity="2.0"/>
  </joint>

  <link name="palm">
    <inertial><origin xyz="0 0 0.015"/><mass value="0.3"/>
      <inertia ixx="4e-4" iyy="1e-4" izz="4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.015"/><geometry><box size="0.05 0.13 0.03"/></geometry><material name="finger_grey"/></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.05 0.13 0.03"/></geometry></collision>
  </link>
  <joint name="wrist_roll" type="revolute">
    <parent link="link4"/><child link="palm"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="5" velocity="2.5"/>
  </joint>

  <link name="finger_left">
    <inertial><origin xyz="0 0.010 0.045"/><mass value="0.1"/>
      <inertia ixx="7e-5" iyy="7e-5" izz="5e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0.010 0.0415"/><geometry><box size="0.022 0.008 0.083"/></geometry><material name="finger_grey"/></visual>
    <collision><origin xyz="0 0.010 0.0415"/><geometry><box size="0.022 0.008 0.083"/></geometry></collision>
  </link>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="palm"/><child link="finger_left"/>
    <origin xyz="0 0 0.03"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.05" effort="15" velocity="0.1"/>
  </joint>
  <link name="pad_left">
    <inertial><origin xyz="0 0.003 0"/><mass value="0.1"/>
      <inertia ixx="1.1e-5" iyy="1.5e-5" izz="5.5e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0.003 0"/><geometry><box size="0.026 0.006 0.036"/></geometry><material name="pad_rubber"/></visual>
    <collision><origin xyz="0 0.003 0"/><geometry><box size="0.026 0.006 0.036"/></geometry></collision>
  </link>
  <joint name="pad_left_joint" type="prismatic">
    <parent link="finger_left"/><child link="pad_left"/>
    <origin xyz="0 0 0.065"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.005" effort="100" velocity="1"/>
  </joint>

  <link name="finger_right">
    <inertial><origin xyz="0 -0.010 0.045"/><mass value="0.1"/>
      <inertia ixx="7e-5" iyy="7e-5" izz="5e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 -0.010 0.0415"/><geometry><box size="0.022 0.008 0.083"/></geometry><material name="finger_grey"/></visual>
    <collision><origin xyz="0 -0.010 0.0415"/><geometry><box size="0.022 0.008 0.083"/></geometry></collision>
  </link>
  <joint name="finger_right_joint" type="prismatic">
    <parent link="palm"/><child link="finger_right"/>
    <origin xyz="0 0 0.03"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.05" effort="15" velocity="0.1"/>
    <mimic joint="finger_left_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="pad_right">
    <inertial><origin xyz="0 -0.003 0"/><mass value="0.1"/>
      <inertia ixx="1.1e-5" iyy="1.5e-5" izz="5.5e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 -0.003 0"/><geometry><box size="0.026 0.006 0.036"/></geometry><material name="pad_rubber"/></visual>
    <collision><origin xyz="0 -0.003 0"/><geometry><box size="0.026 0.006 0.036"/></geometry></collision>
  </link>
  <joint name="pad_right_joint" type="prismatic">
    <parent link="finger_right"/><child link="pad_right"/>
    <origin xyz="0 0 0.065"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.005" effort="100" velocity="1"/>
  </joint>

  <link name="tcp"/>
  <joint name="tcp_mount" type="fixed">
    <parent link="palm"/><child link="tcp"/>
    <origin xyz="0 0 0.095"/>
  </joint>

  <link name="wrist_camera">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><box size="0.03 0.03 0.03"/></geometry><material name="sensor_black"/></visual>
  </link>
  <joint name="camera_mount" type="fixed">
    <parent link="palm"/><child link="wrist_camera"/>
    <origin xyz="0.045 0 0.02" rpy="0 -0.18 0"/>
  </joint>
</robot>
