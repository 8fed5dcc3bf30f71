<!-- goal suite: one shared tabletop for every instruction — a red and a blue push-button,
     a red and a blue block, a plate, and a half-open drawer. The same seed gives the same
     scene for every instruction, so only the words say what to do. -->
<mujoco model="goal-tabletop">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="button_red_base" pos="-0.2 0.8 0">
      <geom type="cylinder" pos="0 0 0.015" size="0.04 0.015" rgba="0.3 0.3 0.3 1"/>
      <body name="button_red" pos="0 0 0.04">
        <joint name="button_red" type="slide" axis="0 0 -1" range="0 0.016" limited="true" stiffness="40" damping="1"/>
        <geom name="button_red" type="cylinder" size="0.027 0.01" rgba="0.9 0.1 0.1 1" mass="0.03"/>
      </body>
    </body>
    <body name="button_blue_base" pos="0.2 0.8 0">
      <geom type="cylinder" pos="0 0 0.015" size="0.04 0.015" rgba="0.3 0.3 0.3 1"/>
      <body name="button_blue" pos="0 0 0.04">
        <joint name="button_blue" type="slide" axis="0 0 -1" range="0 0.016" limited="true" stiffness="40" damping="1"/>
        <geom name="button_blue" type="cylinder" size="0.027 0.01" rgba="0.1 0.25 0.95 1" mass="0.03"/>
      </body>
    </body>
    <body name="plate" pos="0 0.6 0">
      <geom name="plate" class="visual" type="cylinder" pos="0 0 0.002" size="0.06 0.002" rgba="0.95 0.95 0.95 1"/>
      <geom name="plate_rim" class="visual" type="cylinder" pos="0 0 0.001" size="0.066 0.001" rgba="0.2 0.2 0.2 1"/>
    </body>
    <body name="block_red" pos="-0.15 0.55 0.022">
      <freejoint name="block_red"/>
      <geom name="block_red" type="box" size="0.022 0.022 0.022" rgba="0.9 0.15 0.1 1" mass="0.08" friction="0.8 0.005 0.0001"/>
    </body>
    <body name="block_blue" pos="0.15 0.55 0.022">
      <freejoint name="block_blue"/>
      <geom name="block_blue" type="box" size="0.022 0.022 0.022" rgba="0.1 0.3 0.9 1" mass="0.08" friction="0.8 0.005 0.0001"/>
    </body>
    <body name="cabinet" pos="0 0.92 0">
      <geom name="cab_top" class="visual" type="box" pos="0 0 0.155" size="0.13 0.1 0.01" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_l" class="visual" type="box" pos="-0.125 0 0.08" size="0.01 0.1 0.08" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_r" class="visual" type="box" pos="0.125 0 0.08" size="0.01 0.1 0.08" rgba="0.45 0.3 0.2 1"/>
      <geom name="cab_back" class="visual" type="box" pos="0 0.095 0.08" size="0.13 0.01 0.08" rgba="0.45 0.3 0.2 1"/>
      <body name="drawer" pos="0 0 0">
        <joint name="drawer" type="slide" axis="0 -1 0" range="0 0.14" limited="true" damping="4"/>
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
    <exclude body1="button_red_base" body2="button_red"/>
    <exclude body1="button_blue_base" body2="button_blue"/>
    <exclude body1="cabinet" body2="drawer"/>
  </contact>
</mujoco>
