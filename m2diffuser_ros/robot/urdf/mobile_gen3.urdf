<?xml version="1.0"?>
<!--
  10-DoF mobile manipulator of M2Diffuser: holonomic base (virtual base_x, base_y, base_theta) +
  Kinova Gen3 7-DoF arm + parallel gripper (Robotiq 2F-85 class, modelled open and rigid).
  Kinematic facts: shared/robot/kinematics.md. Units: metres, radians.
  Collision geometry is primitives only (box, cylinder, sphere): cylinders approximate each arm
  link along the segment to the next joint, with the radii of kinematics.md.
  The gripper stroke is not a joint here; m2diffuser_ros.robot moves the finger points analytically.
-->
<robot name="mobile_gen3">
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="base_y_link"/>

  <joint name="base_x" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.0" upper="6.0" effort="1000" velocity="1.0"/>
  </joint>
  <joint name="base_y" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.0" upper="6.0" effort="1000" velocity="1.0"/>
  </joint>
  <joint name="base_theta" type="revolute">
    <parent link="base_y_link"/>
    <child link="base_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1000" velocity="1.0"/>
  </joint>

  <!-- Base body: 0.60 x 0.50 x 0.30 m box standing on the floor; base_link origin on the floor. -->
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.60 0.50 0.30"/></geometry>
    </collision>
  </link>

  <joint name="arm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="arm_base_link"/>
    <origin xyz="0.15 0 0.35" rpy="0 0 0"/>
  </joint>
  <link name="arm_base_link">
    <!-- pedestal between the base top (z = 0.30) and the arm base (z = 0.35) -->
    <collision>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.05"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.078215" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.15643"/></geometry>
    </collision>
  </link>

  <joint name="joint_1" type="revolute">
    <parent link="arm_base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.15643" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="39" velocity="1.39"/>
  </joint>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0 0.0026875 -0.06419" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.12838"/></geometry>
    </collision>
  </link>

  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <origin xyz="0 0.005375 -0.12838" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24" upper="2.24" effort="39" velocity="1.39"/>
  </joint>
  <link name="half_arm_1_link">
    <collision>
      <origin xyz="0 -0.10519 -0.0031875" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.21038"/></geometry>
    </collision>
  </link>

  <joint name="joint_3" type="revolute">
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="39" velocity="1.39"/>
  </joint>
  <link name="half_arm_2_link">
    <collision>
      <origin xyz="0 0.0031875 -0.10519" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.21038"/></geometry>
    </collision>
  </link>

  <joint name="joint_4" type="revolute">
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0.006375 -0.21038" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" effort="39" velocity="1.39"/>
  </joint>
  <link name="forearm_link">
    <collision>
      <origin xyz="0 -0.104215 -0.0031875" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.20843"/></geometry>
    </collision>
  </link>

  <joint name="joint_5" type="revolute">
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="9" velocity="1.22"/>
  </joint>
  <link name="spherical_wrist_1_link">
    <collision>
      <origin xyz="0 0.0000875 -0.052965" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.10593"/></geometry>
    </collision>
  </link>

  <joint name="joint_6" type="revolute">
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="2.09" effort="9" velocity="1.22"/>
  </joint>
  <link name="spherical_wrist_2_link">
    <collision>
      <origin xyz="0 -0.052965 -0.0000875" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.10593"/></geometry>
    </collision>
  </link>

  <joint name="joint_7" type="revolute">
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="9" velocity="1.22"/>
  </joint>
  <link name="bracelet_link">
    <collision>
      <origin xyz="0 0 -0.0307625" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.061525"/></geometry>
    </collision>
  </link>

  <!-- Tool flange: approach axis +z. -->
  <joint name="flange_mount" type="fixed">
    <parent link="bracelet_link"/>
    <child link="tool_flange"/>
    <origin xyz="0 0 -0.061525" rpy="3.141592653589793 0 0"/>
  </joint>
  <link name="tool_flange">
    <!-- gripper body: 0.05 (x) x 0.09 (y, finger travel) x 0.10 (z, approach) from the flange -->
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.05 0.09 0.10"/></geometry>
    </collision>
  </link>

  <!-- Fingers drawn fully open (0.085 m between the pads); they slide along the flange y axis. -->
  <joint name="left_finger_mount" type="fixed">
    <parent link="tool_flange"/>
    <child link="left_finger_link"/>
    <origin xyz="0 0.0525 0.125" rpy="0 0 0"/>
  </joint>
  <link name="left_finger_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.05"/></geometry>
    </collision>
  </link>
  <joint name="right_finger_mount" type="fixed">
    <parent link="tool_flange"/>
    <child link="right_finger_link"/>
    <origin xyz="0 -0.0525 0.125" rpy="0 0 0"/>
  </joint>
  <link name="right_finger_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.05"/></geometry>
    </collision>
  </link>

  <!-- Tool centre point, between the fingertips, 0.15 m beyond the flange along +z. -->
  <joint name="tcp_mount" type="fixed">
    <parent link="tool_flange"/>
    <child link="tcp_link"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
  <link name="tcp_link"/>
</robot>
