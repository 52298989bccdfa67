<!-- expect: <mujoco> | this is an MJCF file (<mujoco>, MuJoCo's format), not a URDF -->
<mujoco model="box">
  <worldbody>
    <body name="a"><joint type="hinge"/><geom type="box" size="1 1 1"/></body>
  </worldbody>
</mujoco>
