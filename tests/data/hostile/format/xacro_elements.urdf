<?xml version="1.0"?>
<!-- expect: <xacro:property> | an unexpanded xacro file; run xacro first: `xacro xacro_elements.urdf > xacro_elements.expanded.urdf` -->
<robot name="hostile" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="l" value="0.3"/>
  <xacro:macro name="leg"><link name="leg"/></xacro:macro>
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
</robot>
