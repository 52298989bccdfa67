<?xml version="1.0"?>
<!-- A robot without joints: one link, 2 kg, its centre of mass 0.1 m above the origin. -->
<robot name="one_link">
  <link name="base">
    <inertial><origin xyz="0 0 0.1"/><mass value="2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/></inertial>
  </link>
</robot>
