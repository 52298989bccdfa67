<?xml version="1.0"?>
<!-- PyBullet's as-loaded inertias (default flags, tests/test_diagnosis.py): 'arm' has one collision box
     at its inertial frame (Bullet uses the box itself), its fixed-joint child 'tip' one box away from its
     inertial frame (a compound shape: the box's bounding box and the compound's collision margin), 'bare'
     no collision geometry, the welded 'sensor' no mass (Bullet computes no tensor for it). Their URDF
     tensors are none of those. -->
<robot name="pybullet_geometry">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0.1"/><mass value="2"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0" izz="0.04"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.2 0.3"/></geometry></collision>
  </link>
  <link name="tip">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="1"/>
      <inertia ixx="0.002" ixy="0.0005" ixz="0.0002" iyy="0.003" iyz="0" izz="0.004"/></inertial>
    <collision><origin xyz="0 0.01 0"/><geometry><box size="0.04 0.06 0.08"/></geometry></collision>
  </link>
  <link name="bare">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0025"/></inertial>
  </link>
  <link name="sensor">
    <inertial><mass value="0"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="2e-6"/></inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit effort="10" lower="-3" upper="3" velocity="5"/>
  </joint>
  <joint name="weld" type="fixed">
    <parent link="arm"/><child link="tip"/><origin xyz="0 0 0.3" rpy="0 0 0.5"/>
  </joint>
  <joint name="sensor_weld" type="fixed">
    <parent link="arm"/><child link="sensor"/><origin xyz="0 0.05 0.2"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="tip"/><child link="bare"/><origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>
    <limit effort="10" lower="-3" upper="3" velocity="5"/>
  </joint>
</robot>
