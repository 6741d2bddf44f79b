<?xml version="1.0"?>
<!--
  Clearpath Husky A200 mobile base, described from its published dimensions
  (husky_description: base_x/y/z_size, wheelbase, track, wheel_radius, wheel_length,
  wheel_vertical_offset, bumper and top-plate placements) with primitive geometry.

  base_footprint lies on the ground under the chassis centre; base_link is 0.13228 m above it.
  Wheels are fixed links: the planner poses the base in SE(2) and never spins them.
-->
<robot name="husky">
  <material name="husky_yellow"><color rgba="0.996 0.741 0.0 1.0"/></material>
  <material name="husky_dark_grey"><color rgba="0.25 0.25 0.25 1.0"/></material>
  <material name="husky_black"><color rgba="0.08 0.08 0.08 1.0"/></material>

  <link name="base_footprint"/>

  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.13228" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.12375" rpy="0 0 0"/>
      <geometry><box size="0.9874 0.5709 0.2475"/></geometry>
      <material name="husky_yellow"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.12375" rpy="0 0 0"/>
      <geometry><box size="0.9874 0.5709 0.2475"/></geometry>
    </collision>
    <inertial>
      <mass value="46.034"/>
      <origin xyz="-0.00065 -0.085 0.062" rpy="0 0 0"/>
      <inertia ixx="0.6022" ixy="-0.02364" ixz="-0.1197" iyy="1.7386" iyz="-0.001544" izz="2.0296"/>
    </inertial>
  </link>

  <joint name="top_plate_joint" type="fixed">
    <parent link="base_link"/>
    <child link="top_plate_link"/>
    <origin xyz="0.0812 0 0.245" rpy="0 0 0"/>
  </joint>
  <link name="top_plate_link">
    <visual>
      <origin xyz="0 0 0.00325" rpy="0 0 0"/>
      <geometry><box size="0.79 0.5709 0.0065"/></geometry>
      <material name="husky_dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.00325" rpy="0 0 0"/>
      <geometry><box size="0.79 0.5709 0.0065"/></geometry>
    </collision>
  </link>

  <joint name="front_bumper_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_bumper_link"/>
    <origin xyz="0.48 0 0.091" rpy="0 0 0"/>
  </joint>
  <link name="front_bumper_link">
    <visual>
      <geometry><box size="0.0274 0.5709 0.1"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <geometry><box size="0.0274 0.5709 0.1"/></geometry>
    </collision>
  </link>

  <joint name="rear_bumper_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rear_bumper_link"/>
    <origin xyz="-0.48 0 0.091" rpy="0 0 3.14159265359"/>
  </joint>
  <link name="rear_bumper_link">
    <visual>
      <geometry><box size="0.0274 0.5709 0.1"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <geometry><box size="0.0274 0.5709 0.1"/></geometry>
    </collision>
  </link>

  <!-- Wheels: wheelbase 0.512 m, track 0.5708 m, radius 0.1651 m, width 0.1143 m,
       centres 0.03282 m above base_link (so they touch the ground). -->
  <joint name="front_left_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_left_wheel_link"/>
    <origin xyz="0.256 0.2854 0.03282" rpy="0 0 0"/>
  </joint>
  <link name="front_left_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
    </collision>
  </link>

  <joint name="front_right_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_right_wheel_link"/>
    <origin xyz="0.256 -0.2854 0.03282" rpy="0 0 0"/>
  </joint>
  <link name="front_right_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
    </collision>
  </link>

  <joint name="rear_left_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rear_left_wheel_link"/>
    <origin xyz="-0.256 0.2854 0.03282" rpy="0 0 0"/>
  </joint>
  <link name="rear_left_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
    </collision>
  </link>

  <joint name="rear_right_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rear_right_wheel_link"/>
    <origin xyz="-0.256 -0.2854 0.03282" rpy="0 0 0"/>
  </joint>
  <link name="rear_right_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
      <material name="husky_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1651" length="0.1143"/></geometry>
    </collision>
  </link>
</robot>
