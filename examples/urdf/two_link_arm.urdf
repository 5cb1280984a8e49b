<?xml version="1.0"?>
<!-- The two-link manipulator of Sec. 5 of the paper (Table 1, from Spong): two uniform links moving in the
     vertical x-y plane, joint axes along z, gravity along -y (from_urdf(..., gravity=(0, -9.8, 0))).
     Link i: mass m_i, length l_i = 1 m, centre of mass at l_ci = 0.5 m on the link's x axis, I_i = m_i l_i^2 / 12
     about the centre of mass (only izz acts: the motion is planar; ixx, iyy make the inertia physical).
     Written for esiac_sym (MIT licence, as the project). Its H, C and G are es.library.two_link_manipulator's with
     gravity="spong" (tests/test_urdf.py): the paper's G_1 (l_2 where Spong has l_c2) is not the gradient of any
     potential, so no rigid-body description gives it. -->
<robot name="two_link_arm">
  <link name="base"/>
  <joint name="q1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" effort="1000"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.8333333333333334" iyz="0" izz="0.8333333333333334"/>
    </inertial>
  </link>
  <joint name="q2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" effort="1000"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.4166666666666667" iyz="0" izz="0.4166666666666667"/>
    </inertial>
  </link>
</robot>
