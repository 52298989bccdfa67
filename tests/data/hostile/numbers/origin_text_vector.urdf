<?xml version="1.0"?>
<!-- expect: joint 'j1' <origin> | attribute xyz='${l} 0 0' is not 3 numbers -->
<robot name="hostile">
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="a"/><child link="b"/><origin xyz="${l} 0 0"/><axis xyz="0 0 1"/></joint>
</robot>
