<?xml version="1.0"?>
<!--
  The two-link arm of Jung, Bae & Tomizuka (STD DOB), Section V.
  Point masses m1 = m2 = 5 kg at the link tips, l1 = l2 = 0.4 m.
  Both joint axes are parallel and horizontal (-y), so the arm moves in the vertical
  x-z plane with gravity along -z. q1 is measured from the horizontal (+x), positive
  raising the arm; q2 is the elbow angle relative to link 1.
  Then M(q) is the paper's eq. (23) and
  G(q) = [(m1+m2) g l1 cos q1 + m2 g l2 cos(q1+q2), m2 g l2 cos(q1+q2)].
  The visual geometry is drawing only (no mass): a rod per link, a sphere per mass.
  Effort limits are set high (1000 N m) so that they do not shape the paper's scenario.
-->
<robot name="two_link">
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="mass"><color rgba="0.85 0.3 0.2 1"/></material>

  <link name="base">
    <visual>
      <geometry><box size="0.08 0.08 0.08"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="10"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.4"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="mass"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="10"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.4"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="mass"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
