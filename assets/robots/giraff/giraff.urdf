<?xml version="1.0"?>
<!-- A low-poly Giraff-like telepresence robot built from primitives.
     The base is driven through virtual x / y / yaw joints, as ManiSkill drives Fetch's base.
     Frames: x forward, y left, z up; the root sits on the floor under the base centre. -->
<robot name="giraff">
  <link name="root">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="root_x_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="root_y_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="root_x_axis_joint" type="prismatic">
    <parent link="root"/><child link="root_x_link"/>
    <axis xyz="1 0 0"/>
    <limit effort="1000" lower="-50" upper="50" velocity="2.0"/>
  </joint>
  <joint name="root_y_axis_joint" type="prismatic">
    <parent link="root_x_link"/><child link="root_y_link"/>
    <axis xyz="0 1 0"/>
    <limit effort="1000" lower="-50" upper="50" velocity="2.0"/>
  </joint>
  <joint name="root_z_rotation_joint" type="continuous">
    <parent link="root_y_link"/><child link="base_link"/>
    <axis xyz="0 0 1"/>
  </joint>

  <!-- Round base 0.5 m across, 2 cm above the floor so it never rubs; mast to the head. -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.2"/>
      <mass value="20"/>
      <inertia ixx="0.6" ixy="0" ixz="0" iyy="0.6" iyz="0" izz="0.65"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.17"/>
      <geometry><cylinder radius="0.25" length="0.30"/></geometry>
      <material name="base_grey"><color rgba="0.82 0.83 0.85 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.6"/>
      <geometry><cylinder radius="0.03" length="0.56"/></geometry>
      <material name="mast_black"><color rgba="0.15 0.15 0.17 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.17"/>
      <geometry><cylinder radius="0.25" length="0.30"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.6"/>
      <geometry><box size="0.06 0.06 0.56"/></geometry>
    </collision>
  </link>

  <!-- Head: a screen that tilts about y; positive tilt looks down. -->
  <joint name="head_tilt_joint" type="revolute">
    <parent link="base_link"/><child link="head_link"/>
    <origin xyz="0 0 0.9"/>
    <axis xyz="0 1 0"/>
    <limit effort="50" lower="-0.35" upper="1.1" velocity="2.0"/>
  </joint>
  <link name="head_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual>
      <geometry><box size="0.05 0.30 0.20"/></geometry>
      <material name="screen_black"><color rgba="0.08 0.08 0.1 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.05 0.30 0.20"/></geometry>
    </collision>
  </link>
  <joint name="head_camera_joint" type="fixed">
    <parent link="head_link"/><child link="head_camera_link"/>
    <origin xyz="0.03 0 0.07"/>
  </joint>
  <link name="head_camera_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>

  <!-- 2D laser scanner at the front, 15 cm above the floor, just outside the base shell. -->
  <joint name="laser_joint" type="fixed">
    <parent link="base_link"/><child link="laser_link"/>
    <origin xyz="0.255 0 0.15"/>
  </joint>
  <link name="laser_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>

  <!-- Charging contacts at the front, 6 cm above the floor (visual only: the base shell touches). -->
  <joint name="charging_contacts_joint" type="fixed">
    <parent link="base_link"/><child link="charging_contacts_link"/>
    <origin xyz="0.25 0 0.06"/>
  </joint>
  <link name="charging_contacts_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <visual>
      <geometry><box size="0.01 0.12 0.03"/></geometry>
      <material name="copper"><color rgba="0.72 0.45 0.2 1"/></material>
    </visual>
  </link>
</robot>
