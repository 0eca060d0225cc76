<?xml version="1.0"?>
<!-- planar3: a small 3-link arm in the vertical x-z plane, hand-written for fast tests.

     The base frame turns the joint axes (local z) onto world -y, so each joint angle is
     counter-clockwise from the horizontal +x in the x-z plane seen from -y, and gravity (-z,
     Pinocchio's and MuJoCo's default) acts in the plane. Links: lengths 0.4, 0.3, 0.2 m along
     each link's x, uniform rods (centre of mass at mid-length), masses 2.0, 1.5, 0.5 kg,
     inertia about the centre of mass Izz = Iyy = (0.03, 0.012, 0.002) kg m^2 (about m l^2 / 12)
     and Ixx = (1e-3, 5e-4, 1e-4) kg m^2 (the rod's own axis). Joint ranges +-2.9 rad, 4 rad/s,
     efforts (30, 15, 5) N m (holding the arm straight out needs 15.9, 4.2, 0.5 N m), viscous
     damping (0.1, 0.05, 0.02) N m s/rad, no friction. -->
<robot name="planar3">
  <link name="base_link"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="base_link"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="30" velocity="4"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <joint name="joint2" type="revolute">
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <parent link="link1"/>
    <child link="link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="15" velocity="4"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <joint name="joint3" type="revolute">
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <parent link="link2"/>
    <child link="link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="5" velocity="4"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <parent link="link3"/>
    <child link="tip"/>
  </joint>
</robot>
