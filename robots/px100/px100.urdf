<?xml version="1.0"?>
<!--
  Interbotix PincherX-100, written for handteach from the published kinematics
  (px100.urdf.xacro offsets and px100.yaml limits). Link frames and joint axes match
  the real arm so that joint commands mean the same on the simulation and the robot.
  Collision shapes are simple boxes and cylinders that cover each link.
  Masses are close to the real links (servo + bracket), inertias from the boxes.
-->
<robot name="px100">
  <material name="interbotix_black"><color rgba="0.12 0.12 0.12 1"/></material>
  <material name="servo_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="finger_grey"><color rgba="0.6 0.6 0.62 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.02"/>
      <mass value="0.38"/>
      <inertia ixx="0.00037" ixy="0" ixz="0" iyy="0.00037" iyz="0" izz="0.00063"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.02"/>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
      <material name="interbotix_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02"/>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
    </collision>
  </link>

  <joint name="waist" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.05085" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1.0" velocity="3.141592653589793"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0.02"/>
      <mass value="0.07"/>
      <inertia ixx="0.000025" ixy="0" ixz="0" iyy="0.000025" iyz="0" izz="0.00002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.02"/>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
      <material name="servo_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02"/>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
    </collision>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.04225" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9373154697137058" upper="1.8675022996339325" effort="2.0" velocity="3.141592653589793"/>
  </joint>

  <!-- upper arm: from the shoulder axis to the elbow axis at (+0.035, 0, +0.1) -->
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.0175 0 0.05"/>
      <mass value="0.09"/>
      <inertia ixx="0.00009" ixy="0" ixz="0" iyy="0.00009" iyz="0" izz="0.00002"/>
    </inertial>
    <visual>
      <origin xyz="0.0175 0 0.05" rpy="0 0.33667482 0"/>
      <geometry><box size="0.03 0.04 0.106"/></geometry>
      <material name="interbotix_black"/>
    </visual>
    <collision>
      <origin xyz="0.0175 0 0.05" rpy="0 0.33667482 0"/>
      <geometry><box size="0.03 0.04 0.106"/></geometry>
    </collision>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.035 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1118483949131388" upper="1.6057029118347832" effort="2.0" velocity="3.141592653589793"/>
  </joint>

  <link name="forearm_link">
    <inertial>
      <origin xyz="0.05 0 0"/>
      <mass value="0.07"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00006" iyz="0" izz="0.00006"/>
    </inertial>
    <visual>
      <origin xyz="0.05 0 0"/>
      <geometry><box size="0.1 0.03 0.025"/></geometry>
      <material name="interbotix_black"/>
    </visual>
    <collision>
      <origin xyz="0.05 0 0"/>
      <geometry><box size="0.1 0.03 0.025"/></geometry>
    </collision>
  </link>

  <joint name="wrist_angle" type="revolute">
    <parent link="forearm_link"/>
    <child link="gripper_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7453292519943295" upper="2.1467549799530254" effort="1.0" velocity="3.141592653589793"/>
  </joint>

  <link name="gripper_link">
    <inertial>
      <origin xyz="0.035 0 0"/>
      <mass value="0.07"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.00002"/>
    </inertial>
    <visual>
      <origin xyz="0.035 0 0"/>
      <geometry><box size="0.05 0.045 0.035"/></geometry>
      <material name="servo_grey"/>
    </visual>
    <collision>
      <origin xyz="0.035 0 0"/>
      <geometry><box size="0.05 0.045 0.035"/></geometry>
    </collision>
  </link>

  <joint name="ee_arm" type="fixed">
    <parent link="gripper_link"/>
    <child link="ee_arm_link"/>
    <origin xyz="0.063 0 0" rpy="0 0 0"/>
  </joint>

  <link name="ee_arm_link">
    <inertial>
      <origin xyz="0.01 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/>
    </inertial>
    <visual>
      <origin xyz="0.0115 0 0"/>
      <geometry><box size="0.023 0.09 0.012"/></geometry>
      <material name="servo_grey"/>
    </visual>
    <collision>
      <origin xyz="0.0115 0 0"/>
      <geometry><box size="0.023 0.09 0.012"/></geometry>
    </collision>
  </link>

  <joint name="ee_bar" type="fixed">
    <parent link="ee_arm_link"/>
    <child link="fingers_link"/>
    <origin xyz="0.023 0 0" rpy="0 0 0"/>
  </joint>

  <link name="fingers_link">
    <inertial>
      <mass value="0.001"/>
      <inertia ixx="0.0000001" ixy="0" ixz="0" iyy="0.0000001" iyz="0" izz="0.0000001"/>
    </inertial>
  </link>

  <!-- Each finger joint is the distance of its pad's inner face from the gripper centre line [m]. -->
  <joint name="left_finger" type="prismatic">
    <parent link="fingers_link"/>
    <child link="left_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.015" upper="0.037" effort="10" velocity="0.1"/>
  </joint>

  <link name="left_finger_link">
    <inertial>
      <origin xyz="0.015 0.005 0"/>
      <mass value="0.016"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000002" iyz="0" izz="0.000002"/>
    </inertial>
    <visual>
      <origin xyz="0.015 0.005 0"/>
      <geometry><box size="0.04 0.01 0.025"/></geometry>
      <material name="finger_grey"/>
    </visual>
    <collision>
      <origin xyz="0.015 0.005 0"/>
      <geometry><box size="0.04 0.01 0.025"/></geometry>
    </collision>
  </link>

  <joint name="right_finger" type="prismatic">
    <parent link="fingers_link"/>
    <child link="right_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.015" upper="0.037" effort="10" velocity="0.1"/>
  </joint>

  <link name="right_finger_link">
    <inertial>
      <origin xyz="0.015 -0.005 0"/>
      <mass value="0.016"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000002" iyz="0" izz="0.000002"/>
    </inertial>
    <visual>
      <origin xyz="0.015 -0.005 0"/>
      <geometry><box size="0.04 0.01 0.025"/></geometry>
      <material name="finger_grey"/>
    </visual>
    <collision>
      <origin xyz="0.015 -0.005 0"/>
      <geometry><box size="0.04 0.01 0.025"/></geometry>
    </collision>
  </link>

  <!-- Tool centre point between the finger pads, as Interbotix's ee_gripper_link. -->
  <joint name="ee_gripper" type="fixed">
    <parent link="fingers_link"/>
    <child link="ee_gripper_link"/>
    <origin xyz="0.027575 0 0" rpy="0 0 0"/>
  </joint>

  <link name="ee_gripper_link">
    <inertial>
      <mass value="0.001"/>
      <inertia ixx="0.0000001" ixy="0" ixz="0" iyy="0.0000001" iyz="0" izz="0.0000001"/>
    </inertial>
  </link>
</robot>
