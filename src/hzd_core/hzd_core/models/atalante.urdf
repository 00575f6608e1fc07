<?xml version="1.0"?>
<robot name="atalante">
  <material name="frame"><color rgba="0.25 0.35 0.55 1"/></material>
  <material name="joint"><color rgba="0.85 0.55 0.15 1"/></material>
  <material name="boom"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="wearer"><color rgba="0.93 0.76 0.62 1"/></material>
  <link name="world"></link>
  <link name="base_x_link"></link>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="base_x_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="base_y_link"></link>
  <joint name="y" type="prismatic">
    <parent link="base_x_link"/><child link="base_y_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="base_z_link"></link>
  <joint name="z" type="prismatic">
    <parent link="base_y_link"/><child link="base_z_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="base_roll_link"></link>
  <joint name="roll" type="revolute">
    <parent link="base_z_link"/><child link="base_roll_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="base_pitch_link"></link>
  <joint name="pitch" type="revolute">
    <parent link="base_roll_link"/><child link="base_pitch_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="pelvis"><inertial><origin xyz="-0.06 0.0 0.16" rpy="0 0 0"/><mass value="39.6"/><inertia ixx="1.45" ixy="0.0" ixz="0.0" iyy="1.1" iyz="0.0" izz="0.95"/></inertial><visual><origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/><geometry><box size="0.12 0.22 0.15"/></geometry><material name="frame"/></visual></link>
  <joint name="yaw" type="revolute">
    <parent link="base_pitch_link"/><child link="pelvis"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>
  </joint>
  <link name="right_hip_sagittal_link"><inertial><origin xyz="-0.02 -0.06 0.02" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="0.006" ixy="0.0" ixz="0.0" iyy="0.008" iyz="0.0" izz="0.006"/></inertial></link>
  <joint name="right_hip_sagittal" type="revolute">
    <parent link="pelvis"/><child link="right_hip_sagittal_link"/>
    <origin xyz="0.0 -0.11 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-1.8" upper="0.5" effort="200.0" velocity="5.0"/>
  </joint>
  <link name="right_hip_frontal_link"><inertial><origin xyz="0.0 -0.07 -0.05" rpy="0 0 0"/><mass value="2.2"/><inertia ixx="0.008" ixy="0.0" ixz="0.0" iyy="0.008" iyz="0.0" izz="0.005"/></inertial></link>
  <joint name="right_hip_frontal" type="revolute">
    <parent link="right_hip_sagittal_link"/><child link="right_hip_frontal_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-0.5" upper="0.3" effort="200.0" velocity="3.0"/>
  </joint>
  <link name="right_thigh"><inertial><origin xyz="0.0 -0.05000000000000001 -0.16599999999999998" rpy="0 0 0"/><mass value="6.4"/><inertia ixx="0.11" ixy="0.0" ixz="0.0" iyy="0.11" iyz="1.232595164407831e-33" izz="0.02"/></inertial><visual><origin xyz="0.0 0.0 -0.2075" rpy="-0.0 3.141592653589793 0.0"/><geometry><cylinder radius="0.035" length="0.415"/></geometry><material name="frame"/></visual></link>
  <joint name="right_hip_transverse" type="revolute">
    <parent link="right_hip_frontal_link"/><child link="right_thigh"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-0.5" upper="0.5" effort="100.0" velocity="3.0"/>
  </joint>
  <link name="right_shank"><inertial><origin xyz="0.0 -0.04 -0.14525" rpy="0 0 0"/><mass value="4.2"/><inertia ixx="0.065" ixy="0.0" ixz="0.0" iyy="0.065" iyz="0.0" izz="0.012"/></inertial><visual><origin xyz="0.0 0.0 -0.2075" rpy="-0.0 3.141592653589793 0.0"/><geometry><cylinder radius="0.035" length="0.415"/></geometry><material name="frame"/></visual></link>
  <joint name="right_knee" type="revolute">
    <parent link="right_thigh"/><child link="right_shank"/>
    <origin xyz="0.0 0.0 -0.415" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="0.0" upper="2.1" effort="250.0" velocity="6.0"/>
  </joint>
  <link name="right_ankle_link"><inertial><origin xyz="0.0 0.0 0.0" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="0.0005" ixy="0.0" ixz="0.0" iyy="0.0005" iyz="0.0" izz="0.0005"/></inertial></link>
  <joint name="right_ankle_sagittal" type="revolute">
    <parent link="right_shank"/><child link="right_ankle_link"/>
    <origin xyz="0.0 0.0 -0.415" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-0.6" upper="0.5" effort="200.0" velocity="5.0"/>
  </joint>
  <link name="right_foot"><inertial><origin xyz="0.05 0.0 -0.075" rpy="0 0 0"/><mass value="2.4"/><inertia ixx="0.006" ixy="0.0" ixz="0.0" iyy="0.019" iyz="0.0" izz="0.023"/></inertial><visual><origin xyz="0.05 0.0 -0.1" rpy="0.0 0.0 0.0"/><geometry><box size="0.3 0.16 0.03"/></geometry><material name="joint"/></visual></link>
  <joint name="right_ankle_frontal" type="revolute">
    <parent link="right_ankle_link"/><child link="right_foot"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-0.35" upper="0.35" effort="100.0" velocity="3.0"/>
  </joint>
  <link name="right_sole"></link>
  <joint name="right_sole_fixed" type="fixed">
    <parent link="right_foot"/><child link="right_sole"/>
    <origin xyz="0.05 0.0 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="right_sole_front_left"></link>
  <joint name="right_sole_front_left_fixed" type="fixed">
    <parent link="right_foot"/><child link="right_sole_front_left"/>
    <origin xyz="0.2 0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="right_sole_front_right"></link>
  <joint name="right_sole_front_right_fixed" type="fixed">
    <parent link="right_foot"/><child link="right_sole_front_right"/>
    <origin xyz="0.2 -0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="right_sole_back_left"></link>
  <joint name="right_sole_back_left_fixed" type="fixed">
    <parent link="right_foot"/><child link="right_sole_back_left"/>
    <origin xyz="-0.09999999999999999 0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="right_sole_back_right"></link>
  <joint name="right_sole_back_right_fixed" type="fixed">
    <parent link="right_foot"/><child link="right_sole_back_right"/>
    <origin xyz="-0.09999999999999999 -0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="left_hip_sagittal_link"><inertial><origin xyz="-0.02 0.06 0.02" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="0.006" ixy="0.0" ixz="0.0" iyy="0.008" iyz="0.0" izz="0.006"/></inertial></link>
  <joint name="left_hip_sagittal" type="revolute">
    <parent link="pelvis"/><child link="left_hip_sagittal_link"/>
    <origin xyz="0.0 0.11 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-1.8" upper="0.5" effort="200.0" velocity="5.0"/>
  </joint>
  <link name="left_hip_frontal_link"><inertial><origin xyz="0.0 0.07 -0.05" rpy="0 0 0"/><mass value="2.2"/><inertia ixx="0.008" ixy="0.0" ixz="0.0" iyy="0.008" iyz="0.0" izz="0.005"/></inertial></link>
  <joint name="left_hip_frontal" type="revolute">
    <parent link="left_hip_sagittal_link"/><child link="left_hip_frontal_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-0.3" upper="0.5" effort="200.0" velocity="3.0"/>
  </joint>
  <link name="left_thigh"><inertial><origin xyz="0.0 0.05000000000000001 -0.16599999999999998" rpy="0 0 0"/><mass value="6.4"/><inertia ixx="0.11" ixy="0.0" ixz="0.0" iyy="0.11" iyz="-1.232595164407831e-33" izz="0.02"/></inertial><visual><origin xyz="0.0 0.0 -0.2075" rpy="-0.0 3.141592653589793 0.0"/><geometry><cylinder radius="0.035" length="0.415"/></geometry><material name="frame"/></visual></link>
  <joint name="left_hip_transverse" type="revolute">
    <parent link="left_hip_frontal_link"/><child link="left_thigh"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-0.5" upper="0.5" effort="100.0" velocity="3.0"/>
  </joint>
  <link name="left_shank"><inertial><origin xyz="0.0 0.04 -0.14525" rpy="0 0 0"/><mass value="4.2"/><inertia ixx="0.065" ixy="0.0" ixz="0.0" iyy="0.065" iyz="0.0" izz="0.012"/></inertial><visual><origin xyz="0.0 0.0 -0.2075" rpy="-0.0 3.141592653589793 0.0"/><geometry><cylinder radius="0.035" length="0.415"/></geometry><material name="frame"/></visual></link>
  <joint name="left_knee" type="revolute">
    <parent link="left_thigh"/><child link="left_shank"/>
    <origin xyz="0.0 0.0 -0.415" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="0.0" upper="2.1" effort="250.0" velocity="6.0"/>
  </joint>
  <link name="left_ankle_link"><inertial><origin xyz="0.0 0.0 0.0" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="0.0005" ixy="0.0" ixz="0.0" iyy="0.0005" iyz="0.0" izz="0.0005"/></inertial></link>
  <joint name="left_ankle_sagittal" type="revolute">
    <parent link="left_shank"/><child link="left_ankle_link"/>
    <origin xyz="0.0 0.0 -0.415" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-0.6" upper="0.5" effort="200.0" velocity="5.0"/>
  </joint>
  <link name="left_foot"><inertial><origin xyz="0.05 0.0 -0.075" rpy="0 0 0"/><mass value="2.4"/><inertia ixx="0.006" ixy="0.0" ixz="0.0" iyy="0.019" iyz="0.0" izz="0.023"/></inertial><visual><origin xyz="0.05 0.0 -0.1" rpy="0.0 0.0 0.0"/><geometry><box size="0.3 0.16 0.03"/></geometry><material name="joint"/></visual></link>
  <joint name="left_ankle_frontal" type="revolute">
    <parent link="left_ankle_link"/><child link="left_foot"/>
    <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit lower="-0.35" upper="0.35" effort="100.0" velocity="3.0"/>
  </joint>
  <link name="left_sole"></link>
  <joint name="left_sole_fixed" type="fixed">
    <parent link="left_foot"/><child link="left_sole"/>
    <origin xyz="0.05 0.0 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="left_sole_front_left"></link>
  <joint name="left_sole_front_left_fixed" type="fixed">
    <parent link="left_foot"/><child link="left_sole_front_left"/>
    <origin xyz="0.2 0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="left_sole_front_right"></link>
  <joint name="left_sole_front_right_fixed" type="fixed">
    <parent link="left_foot"/><child link="left_sole_front_right"/>
    <origin xyz="0.2 -0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="left_sole_back_left"></link>
  <joint name="left_sole_back_left_fixed" type="fixed">
    <parent link="left_foot"/><child link="left_sole_back_left"/>
    <origin xyz="-0.09999999999999999 0.08 -0.1" rpy="0 0 0"/>
  </joint>
  <link name="left_sole_back_right"></link>
  <joint name="left_sole_back_right_fixed" type="fixed">
    <parent link="left_foot"/><child link="left_sole_back_right"/>
    <origin xyz="-0.09999999999999999 -0.08 -0.1" rpy="0 0 0"/>
  </joint>
</robot>
