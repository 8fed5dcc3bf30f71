<!-- mw8/door-open: a cabinet door hinged on its left edge, opened by pulling its handle
     around the hinge towards the robot. Success: door angle >= 0.9 rad. -->
<mujoco model="door-open">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="door_cabinet" pos="0 0.88 0">
      <geom name="dcab" class="visual" type="box" pos="0 0.1 0.13" size="0.13 0.1 0.13" rgba="0.35 0.35 0.55 1"/>
      <body name="door" pos="-0.12 -0.01 0.13">
        <joint name="door" type="hinge" axis="0 0 -1" range="0 1.7" limited="true" damping="0.6"/>
        <geom name="door_plate" type="box" pos="0.12 0 0" size="0.12 0.008 0.12" rgba="0.55 0.55 0.8 1" mass="0.5"/>
        <geom name="door_handle" type="cylinder" pos="0.2 -0.05 0" size="0.01 0.022" material="metal" mass="0.02"/>
        <geom name="door_post_t" class="visual" type="box" pos="0.2 -0.028 0.017" size="0.005 0.022 0.005" material="metal"/>
        <geom name="door_post_b" class="visual" type="box" pos="0.2 -0.028 -0.017" size="0.005 0.022 0.005" material="metal"/>
        <site name="handle" pos="0.2 -0.05 0" size="0.005" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="door_cabinet" body2="door"/>
  </contact>
</mujoco>
