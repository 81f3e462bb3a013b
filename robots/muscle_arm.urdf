<?xml version="1.0"?>
<!-- A planar two-link arm in the vertical x-z plane for wbc's over-actuation example (robots/muscle_arm.yaml):
     shoulder and elbow rotate about -y, so that a positive angle raises the link (flexion); at q = 0 both links
     point along +x. Upper arm 0.30 m, 2.0 kg; forearm with hand 0.30 m, 1.5 kg; uniform rods of radius 3 cm. -->
<robot name="muscle_arm">
  <link name="base_link">
    <visual><geometry><box size="0.08 0.08 0.08"/></geometry></visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 1.0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="60" velocity="10"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0009" ixy="0" ixz="0" iyy="0.01545" iyz="0" izz="0.01545"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.03" length="0.30"/></geometry>
    </visual>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="40" velocity="10"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.000675" ixy="0" ixz="0" iyy="0.0115875" iyz="0" izz="0.0115875"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.03" length="0.30"/></geometry>
    </visual>
  </link>
  <joint name="wrist" type="fixed">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
  </joint>
  <link name="hand">
    <visual><geometry><sphere radius="0.04"/></geometry></visual>
  </link>
</robot>
