<?xml version="1.0"?>
<!-- expect: <robot> | an unexpanded xacro file; run xacro first -->
<robot name="hostile">
  <xacro:include filename="arm.xacro"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
</robot>
