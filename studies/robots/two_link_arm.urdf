<?xml version="1.0"?>
<!--
  The paper's 2-DOF direct-drive arm (its reference [39]; studies/problems/two_link.toml) as a URDF:
  a vertical-plane arm (the x-z plane, joint axes along y, gravity 9.81 m/s^2 along -z) hanging
  straight down at q = 0, q1 measured from the downward vertical and q2 relative to link 1.

  With link masses m1, m2, link-1 length l1, centre-of-mass distances lc1, lc2 (along the link,
  from the joint) and moments of inertia I1, I2 about the centres of mass (about y), the base
  parameters theta of the analytic model (M11 = t1 + 2 t2 cos q2, M12 = t3 + t2 cos q2, M22 = t3,
  V = t4 (1 - cos q1) + t5 (1 - cos(q1 + q2)) up to a constant) are

      t1 = m1 lc1^2 + m2 (l1^2 + lc2^2) + I1 + I2,   t2 = m2 l1 lc2,   t3 = m2 lc2^2 + I2,
      t4 = (m1 lc1 + m2 l1) g,                        t5 = m2 lc2 g.

  Five equations for seven unknowns: the masses are free. We take m1 = 23.902 kg, m2 = 3.880 kg,
  the masses of the CICESE direct-drive arm (Kelly, Santibanez, Loria, "Control of Robot
  Manipulators in Joint Space", Springer 2005, Table 5.1), and solve for the rest with
  theta = [2.351, 0.084, 0.102, 38.465, 1.825] and g = 9.81:

      lc2 = t5 / (m2 g)                      = 0.04794707693601101 m
      l1  = t2 / (m2 lc2) = t2 g / t5        = 0.45152876712328777 m
      I2  = t3 - m2 lc2^2                    = 0.09308018191557389 kg m^2   (> 0)
      lc1 = (t4 / g - m2 l1) / m1            = 0.09074836265557912 m         (> 0, < l1)
      I1  = t1 - t3 - m2 l1^2 - m1 lc1^2     = 1.2611131653550536 kg m^2    (> 0)

  (close to the arm's published l1 = 0.45 m, lc1 = 0.091 m, lc2 = 0.048 m, I1 = 1.266 kg m^2,
  I2 = 0.093 kg m^2, which theta rounds). Printed with 17 significant digits, so the base
  parameters are reproduced to rounding (tests/test_urdf.py checks them to 1e-12). The moments
  about x equal those about y (links as slender bodies in the plane) and the ones about the link
  axis z are small; they do not enter the planar dynamics, and each set satisfies the triangle
  inequalities of a physical body.
-->
<robot name="two_link_arm">
  <link name="base_link"/>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 -0.09074836265557912" rpy="0 0 0"/>
      <mass value="23.902"/>
      <inertia ixx="1.2611131653550536" iyy="1.2611131653550536" izz="0.05"
               ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.04794707693601101" rpy="0 0 0"/>
      <mass value="3.880"/>
      <inertia ixx="0.09308018191557389" iyy="0.09308018191557389" izz="0.005"
               ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="150" velocity="6"/>
  </joint>

  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 -0.45152876712328777" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="15" velocity="6"/>
  </joint>
</robot>
