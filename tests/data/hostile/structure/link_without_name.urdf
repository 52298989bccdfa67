<?xml version="1.0"?>
<!-- expect: <link> number 2 | required attribute 'name' is missing -->
<robot name="hostile">
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link/>
</robot>
