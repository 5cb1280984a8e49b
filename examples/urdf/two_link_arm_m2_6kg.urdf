<?xml version="1.0"?>
<!-- examples/urdf/two_link_arm.urdf with a heavier second link: m_2 = 6 kg instead of 5 (I_2 = m_2 l_2^2 / 12 = 0.5,
     ixx = m_2 / 1000 as there), es.library.uniform_rod_arm(m2=6.0, gravity="spong") as a URDF. The true plant of
     the model-mismatch scenario of examples/two_link_urdf.py (the design model is two_link_arm.urdf).
     Written for esiac_sym (MIT licence, as the project). -->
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
      <mass value="6"/>
      <inertia ixx="0.006" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
  </link>
</robot>
