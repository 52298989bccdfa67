<?xml version="1.0"?>
<!-- A robot whose joints are all fixed: a base, a post 0.5 m above it and a sensor on the post, rotated 90° about z. -->
<robot name="all_fixed">
  <link name="base">
    <inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <link name="post">
    <inertial><origin xyz="0 0 0.25"/><mass value="1"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="sensor"/>
  <joint name="base_to_post" type="fixed">
    <parent link="base"/><child link="post"/><origin xyz="0 0 0.5"/>
  </joint>
  <joint name="post_to_sensor" type="fixed">
    <parent link="post"/><child link="sensor"/><origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>
