<?xml version="1.0"?>
<!-- gravcomp long test article: the default 7-DOF arm with its two booms twice as long, 2.6 m each
     (see urdf/README.md), for layouts of four and more suspension points.
     Metres, kilograms, radians. Each joint origin rotates about the joint axis by the zero offset,
     so the URDF joint angle equals the Table 2 angle. -->
<robot name="space_arm_7dof_long">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.129167" ixy="0" ixz="0" iyy="0.225" iyz="0" izz="0.129167"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.15" length="0.10"/></geometry>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 -1.30899693899575 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-5.23598775598299" upper="5.23598775598299" velocity="0.1745" effort="400"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="0.0486" ixy="0" ixz="0" iyy="0.1143" iyz="0" izz="0.1143"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.09" length="0.3"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.09" length="0.3"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.3 0 0" rpy="0 -0.959931088596881 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.1745" effort="400"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.275 0 0" rpy="0 0 0"/>
      <mass value="14"/>
      <inertia ixx="0.0448" ixy="0" ixz="0" iyy="0.375317" iyz="0" izz="0.375317"/>
    </inertial>
    <visual>
      <origin xyz="0.275 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.08" length="0.55"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.275 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.08" length="0.55"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.55 0 0" rpy="0 4.18879020478639 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.1745" effort="300"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="1.3 0 0" rpy="0 0 0"/>
      <mass value="64"/>
      <inertia ixx="0.1568" ixy="0" ixz="0" iyy="36.131733" iyz="0" izz="36.131733"/>
    </inertial>
    <visual>
      <origin xyz="1.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.07" length="2.6"/></geometry>
    </visual>
    <collision>
      <origin xyz="1.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.07" length="2.6"/></geometry>
    </collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="2.6 0 0" rpy="0 5.23598775598299 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.1745" effort="300"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="1.3 0 0" rpy="0 0 0"/>
      <mass value="56"/>
      <inertia ixx="0.1372" ixy="0" ixz="0" iyy="31.615267" iyz="0" izz="31.615267"/>
    </inertial>
    <visual>
      <origin xyz="1.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.07" length="2.6"/></geometry>
    </visual>
    <collision>
      <origin xyz="1.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.07" length="2.6"/></geometry>
    </collision>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="2.6 0 0" rpy="0 -2.26892802759263 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.2618" effort="150"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.24 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.018" ixy="0" ixz="0" iyy="0.201" iyz="0" izz="0.201"/>
    </inertial>
    <visual>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </collision>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.48 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.5236" effort="100"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.24 0 0" rpy="0 0 0"/>
      <mass value="9"/>
      <inertia ixx="0.0162" ixy="0" ixz="0" iyy="0.1809" iyz="0" izz="0.1809"/>
    </inertial>
    <visual>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </collision>
  </link>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.48 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="0.5236" effort="100"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0.24 0 0" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.0144" ixy="0" ixz="0" iyy="0.1608" iyz="0" izz="0.1608"/>
    </inertial>
    <visual>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.24 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.06" length="0.48"/></geometry>
    </collision>
  </link>
  <joint name="flange_joint" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0.48 0 0" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
  <joint name="sp1_joint" type="fixed">
    <parent link="link3"/>
    <child link="sp1"/>
    <origin xyz="1.3 0 0" rpy="0 0 0"/>
  </joint>
  <link name="sp1"/>
  <joint name="sp3_joint" type="fixed">
    <parent link="link4"/>
    <child link="sp3"/>
    <origin xyz="1.3 0 0" rpy="0 0 0"/>
  </joint>
  <link name="sp3"/>
  <joint name="sp5_joint" type="fixed">
    <parent link="link6"/>
    <child link="sp5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="sp5"/>
</robot>
