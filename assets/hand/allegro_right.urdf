<?xml version="1.0"?>
<!--
  Right Allegro hand (Wonik Robotics / SimLab), written for activetouch from the
  hand's published dimensions:
  - link lengths, joint origins and axes, collision box sizes and the 12 mm
    fingertip spheres: SimLab's allegro_hand_ros package,
    allegro_hand_description/allegro_hand_description_right.urdf (BSD-2-Clause);
  - joint limits (rad): assets/paper.md §2 (the same values);
  - link masses: estimates of the order of the hand's published weight
    (about 1.1 kg with its motors); inertia tensors are those of the collision
    boxes (spheres for the tips). The grasp is position-driven, so masses only
    shape how fast the joint motors respond.
  Frames: the palm (base_link) has the fingers along +z and the palm side (the
  side the fingers flex towards) facing +x; lengths in metres.

  Touch sensors (activetouch's addition): one DIGIT-like camera per fingertip,
  as a link fixed to the distal link, at the fingertip sphere's centre (the
  tip link's origin: 26.7 mm along the distal link of the index, middle and
  ring fingers, 42.3 mm for the thumb), looking out of the palm-side pad (+x of
  the distal link), 12 mm behind the pad's surface. The closing motion meets
  the object with the fingertip: a camera 9.7 mm further back (17 mm from the
  distal joint) saw the surface at 23-25 mm, the edge of the 25 mm sensing
  range, and missed 35-65% of the physics contacts; here it sees 97% of the
  middle finger's contacts (40 quickstart objects), with patches of a
  quarter to a half of the image. The
  thumb, folded under the palm in the open pose, rarely meets the object
  with its pad (about 1% of its physics contacts show on its sensor).
  Camera convention (OpenGL, as the touch formula assumes): the camera looks
  along its own -z, +y is image up (towards the fingertip), +x image right.
  The loader finds them by name: index_sensor, middle_sensor, ring_sensor,
  thumb_sensor.
-->
<robot name="allegro_hand_right">
  <link name="base_link">
    <inertial>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <mass value="0.4154"/>
      <inertia ixx="7.544356e-04" ixy="0" ixz="0" iyy="3.700397e-04" iyz="0" izz="4.996445e-04"/>
    </inertial>
    <collision>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <geometry><box size="0.0408 0.113 0.095"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <geometry><box size="0.0408 0.113 0.095"/></geometry>
    </visual>
  </link>
  <link name="link_0.0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </visual>
  </link>
  <joint name="joint_0.0" type="revolute">
    <parent link="base_link"/>
    <child link="link_0.0"/>
    <origin xyz="0 0.0435 -0.001542" rpy="-0.08726646255 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="10"/>
  </joint>
  <link name="link_1.0">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </visual>
  </link>
  <joint name="joint_1.0" type="revolute">
    <parent link="link_0.0"/>
    <child link="link_1.0"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="10"/>
  </joint>
  <link name="link_2.0">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </visual>
  </link>
  <joint name="joint_2.0" type="revolute">
    <parent link="link_1.0"/>
    <child link="link_2.0"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="10"/>
  </joint>
  <link name="link_3.0">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </visual>
  </link>
  <joint name="joint_3.0" type="revolute">
    <parent link="link_2.0"/>
    <child link="link_3.0"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="10"/>
  </joint>
  <link name="link_3.0_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.676800e-07" ixy="0" ixz="0" iyy="9.676800e-07" iyz="0" izz="9.676800e-07"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
    </visual>
  </link>
  <joint name="joint_3.0_tip" type="fixed">
    <parent link="link_3.0"/>
    <child link="link_3.0_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="index_sensor">
  </link>
  <joint name="index_sensor_joint" type="fixed">
    <parent link="link_3.0"/>
    <child link="index_sensor"/>
    <origin xyz="0 0 0.0267" rpy="1.5707963268 0 -1.5707963268"/>
  </joint>
  <link name="link_4.0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </visual>
  </link>
  <joint name="joint_4.0" type="revolute">
    <parent link="base_link"/>
    <child link="link_4.0"/>
    <origin xyz="0 0 0.0007" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="10"/>
  </joint>
  <link name="link_5.0">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </visual>
  </link>
  <joint name="joint_5.0" type="revolute">
    <parent link="link_4.0"/>
    <child link="link_5.0"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="10"/>
  </joint>
  <link name="link_6.0">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </visual>
  </link>
  <joint name="joint_6.0" type="revolute">
    <parent link="link_5.0"/>
    <child link="link_6.0"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="10"/>
  </joint>
  <link name="link_7.0">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </visual>
  </link>
  <joint name="joint_7.0" type="revolute">
    <parent link="link_6.0"/>
    <child link="link_7.0"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="10"/>
  </joint>
  <link name="link_7.0_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.676800e-07" ixy="0" ixz="0" iyy="9.676800e-07" iyz="0" izz="9.676800e-07"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
    </visual>
  </link>
  <joint name="joint_7.0_tip" type="fixed">
    <parent link="link_7.0"/>
    <child link="link_7.0_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="middle_sensor">
  </link>
  <joint name="middle_sensor_joint" type="fixed">
    <parent link="link_7.0"/>
    <child link="middle_sensor"/>
    <origin xyz="0 0 0.0267" rpy="1.5707963268 0 -1.5707963268"/>
  </joint>
  <link name="link_8.0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </visual>
  </link>
  <joint name="joint_8.0" type="revolute">
    <parent link="base_link"/>
    <child link="link_8.0"/>
    <origin xyz="0 -0.0435 -0.001542" rpy="0.08726646255 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="10"/>
  </joint>
  <link name="link_9.0">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </visual>
  </link>
  <joint name="joint_9.0" type="revolute">
    <parent link="link_8.0"/>
    <child link="link_9.0"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="10"/>
  </joint>
  <link name="link_10.0">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </visual>
  </link>
  <joint name="joint_10.0" type="revolute">
    <parent link="link_9.0"/>
    <child link="link_10.0"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="10"/>
  </joint>
  <link name="link_11.0">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </visual>
  </link>
  <joint name="joint_11.0" type="revolute">
    <parent link="link_10.0"/>
    <child link="link_11.0"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="10"/>
  </joint>
  <link name="link_11.0_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.676800e-07" ixy="0" ixz="0" iyy="9.676800e-07" iyz="0" izz="9.676800e-07"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
    </visual>
  </link>
  <joint name="joint_11.0_tip" type="fixed">
    <parent link="link_11.0"/>
    <child link="link_11.0_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="ring_sensor">
  </link>
  <joint name="ring_sensor_joint" type="fixed">
    <parent link="link_11.0"/>
    <child link="ring_sensor"/>
    <origin xyz="0 0 0.0267" rpy="1.5707963268 0 -1.5707963268"/>
  </joint>
  <link name="link_12.0">
    <inertial>
      <origin xyz="0.0091 -0.009 0.0145" rpy="0 0 0"/>
      <mass value="0.0176"/>
      <inertia ixx="4.731833e-06" ixy="0" ixz="0" iyy="4.916105e-06" iyz="0" izz="3.575205e-06"/>
    </inertial>
    <collision>
      <origin xyz="0.0091 -0.009 0.0145" rpy="0 0 0"/>
      <geometry><box size="0.0358 0.034 0.0455"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0091 -0.009 0.0145" rpy="0 0 0"/>
      <geometry><box size="0.0358 0.034 0.0455"/></geometry>
    </visual>
  </link>
  <joint name="joint_12.0" type="revolute">
    <parent link="base_link"/>
    <child link="link_12.0"/>
    <origin xyz="-0.0182 0.019333 -0.045987" rpy="0 -1.65806278845 -1.5707963259"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.263" upper="1.396" effort="10" velocity="10"/>
  </joint>
  <link name="link_13.0">
    <inertial>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.060627e-06" ixy="0" ixz="0" iyy="6.916379e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0177"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0177"/></geometry>
    </visual>
  </link>
  <joint name="joint_13.0" type="revolute">
    <parent link="link_12.0"/>
    <child link="link_13.0"/>
    <origin xyz="-0.027 0.005 0.0399" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.105" upper="1.163" effort="10" velocity="10"/>
  </joint>
  <link name="link_14.0">
    <inertial>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <mass value="0.038"/>
      <inertia ixx="1.076100e-05" ixy="0" ixz="0" iyy="9.582713e-06" iyz="0" izz="3.611298e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0514"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0514"/></geometry>
    </visual>
  </link>
  <joint name="joint_14.0" type="revolute">
    <parent link="link_13.0"/>
    <child link="link_14.0"/>
    <origin xyz="0 0 0.0177" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.189" upper="1.644" effort="10" velocity="10"/>
  </joint>
  <link name="link_15.0">
    <inertial>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <mass value="0.0388"/>
      <inertia ixx="8.230579e-06" ixy="0" ixz="0" iyy="7.027488e-06" iyz="0" izz="3.687326e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0423"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0423"/></geometry>
    </visual>
  </link>
  <joint name="joint_15.0" type="revolute">
    <parent link="link_14.0"/>
    <child link="link_15.0"/>
    <origin xyz="0 0 0.0514" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.162" upper="1.719" effort="10" velocity="10"/>
  </joint>
  <link name="link_15.0_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.676800e-07" ixy="0" ixz="0" iyy="9.676800e-07" iyz="0" izz="9.676800e-07"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
    </visual>
  </link>
  <joint name="joint_15.0_tip" type="fixed">
    <parent link="link_15.0"/>
    <child link="link_15.0_tip"/>
    <origin xyz="0 0 0.0423" rpy="0 0 0"/>
  </joint>
  <link name="thumb_sensor">
  </link>
  <joint name="thumb_sensor_joint" type="fixed">
    <parent link="link_15.0"/>
    <child link="thumb_sensor"/>
    <origin xyz="0 0 0.0423" rpy="1.5707963268 0 -1.5707963268"/>
  </joint>
</robot>
