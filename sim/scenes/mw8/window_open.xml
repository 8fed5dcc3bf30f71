<!-- mw8/window-open: a pane that slides along +x in a frame, moved by its handle.
     Success: pane opened >= 0.15 m (travel 0.2 m). -->
<mujoco model="window-open">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="window" pos="-0.08 0.82 0">
      <geom name="frame_back" class="visual" type="box" pos="0.1 0.025 0.15" size="0.23 0.008 0.14" rgba="0.85 0.85 0.8 1"/>
      <geom name="frame_bottom" type="box" pos="0.1 0 0.02" size="0.23 0.03 0.02" rgba="0.4 0.4 0.45 1"/>
      <geom name="frame_top" class="visual" type="box" pos="0.1 0 0.29" size="0.23 0.03 0.012" rgba="0.4 0.4 0.45 1"/>
      <geom name="frame_l" class="visual" type="box" pos="-0.13 0 0.155" size="0.012 0.03 0.145" rgba="0.4 0.4 0.45 1"/>
      <geom name="frame_r" class="visual" type="box" pos="0.33 0 0.155" size="0.012 0.03 0.145" rgba="0.4 0.4 0.45 1"/>
      <body name="pane" pos="0 0 0.155">
        <joint name="pane" type="slide" axis="1 0 0" range="0 0.2" limited="true" damping="3"/>
        <geom name="pane" type="box" size="0.11 0.006 0.12" rgba="0.55 0.75 0.9 0.8" mass="0.3" contype="0" conaffinity="0"/>
        <geom name="handle" type="box" pos="-0.08 -0.035 0" size="0.01 0.025 0.035" rgba="0.15 0.15 0.15 1" mass="0.02"/>
        <site name="handle" pos="-0.08 -0.045 0" size="0.005" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="window" body2="pane"/>
  </contact>
</mujoco>
