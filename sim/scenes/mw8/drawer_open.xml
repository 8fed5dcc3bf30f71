<!-- mw8/drawer-open: a drawer in a cabinet, sliding towards the robot (-y) by up to 0.16 m,
     with a bar handle. Success: opening >= 0.12 m. -->
<mujoco model="drawer-open">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="cabinet" pos="0 0.86 0">
      <geom name="cab_top" class="visual" type="box" pos="0 0 0.155" size="0.13 0.1 0.01" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_l" class="visual" type="box" pos="-0.125 0 0.08" size="0.01 0.1 0.08" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_r" class="visual" type="box" pos="0.125 0 0.08" size="0.01 0.1 0.08" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_back" class="visual" type="box" pos="0 0.095 0.08" size="0.13 0.01 0.08" rgba="0.45 0.3 0.2 1"/>
      <body name="drawer" pos="0 0 0">
        <joint name="drawer" type="slide" axis="0 -1 0" range="0 0.16" limited="true" damping="4"/>
        <geom name="drawer_front" type="box" pos="0 -0.1 0.08" size="0.115 0.008 0.065" rgba="0.2 0.5 0.3 1" mass="0.3"/>
        <geom name="drawer_bottom" class="visual" type="box" pos="0 0 0.02" size="0.11 0.095 0.006" rgba="0.2 0.45 0.28 1"/>
        <geom name="drawer_handle" type="capsule" fromto="-0.07 -0.15 0.09 0.07 -0.15 0.09" size="0.008" material="metal" mass="0.02"/>
        <geom name="handle_post_l" class="visual" type="box" pos="-0.07 -0.127 0.09" size="0.005 0.02 0.005" material="metal"/>
        <geom name="handle_post_r" class="visual" type="box" pos="0.07 -0.127 0.09" size="0.005 0.02 0.005" material="metal"/>
        <site name="handle" pos="0 -0.15 0.09" size="0.005" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="cabinet" body2="drawer"/>
  </contact>
</mujoco>
