<?xml version="1.0"?>
<!-- expect: <sdf> | this is an SDF file (<sdf>), not a URDF; convert it to URDF first -->
<sdf version="1.9">
  <model name="box">
    <link name="a"><inertial><mass>1</mass></inertial></link>
  </model>
</sdf>
