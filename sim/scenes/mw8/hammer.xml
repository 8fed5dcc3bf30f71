<!-- mw8/hammer: pick up the hammer by its handle and drive the nail into the block with its head.
     Success: nail driven in > 0.09 m (travel 0.12 m). -->
<mujoco model="hammer">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="hammer" pos="0 0.5 0.013">
      <freejoint name="hammer"/>
      <geom name="hammer_handle" type="box" size="0.011 0.08 0.012" rgba="0.6 0.4 0.2 1" mass="0.06" friction="1.5 0.01 0.001"/>
      <geom name="hammer_head" type="box" pos="0 0.095 0.004" size="0.035 0.016 0.018" material="metal" mass="0.08"/>
      <site name="head_face" pos="0 0.111 0.004" size="0.005" rgba="0 0 0 0"/>
    </body>
    <body name="nail_block" pos="0 0.88 0">
      <geom name="nail_block" type="box" pos="0 0 0.08" size="0.07 0.04 0.08" rgba="0.55 0.35 0.25 1"/>
      <body name="nail" pos="0 -0.04 0.06">
        <joint name="nail" type="slide" axis="0 1 0" range="0 0.12" limited="true" damping="1.5" frictionloss="0.5"/>
        <geom name="nail_shaft" type="cylinder" pos="0 -0.06 0" zaxis="0 1 0" size="0.007 0.06" material="metal" mass="0.02"/>
        <geom name="nail_head" type="cylinder" pos="0 -0.122 0" zaxis="0 1 0" size="0.02 0.004" rgba="0.85 0.85 0.2 1" mass="0.01"/>
        <site name="nail_tip" pos="0 -0.126 0" size="0.005" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="nail_block" body2="nail"/>
  </contact>
</mujoco>
