<!-- mw8/button-press: a button on the front face of a box, pressed along +y.
     Success: pressed depth >= 0.025 m (travel 0.04 m, 0.015 m from flush). -->
<mujoco model="button-press">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="button_box" pos="0 0.86 0">
      <geom name="button_box" type="box" pos="0 0 0.1" size="0.08 0.05 0.1" rgba="0.75 0.15 0.12 1"/>
      <body name="button" pos="0 -0.05 0.1">
        <joint name="button" type="slide" axis="0 1 0" range="0 0.04" limited="true" stiffness="30" damping="1"/>
        <geom name="button" type="cylinder" pos="0 -0.02 0" zaxis="0 1 0" size="0.026 0.02" rgba="0.95 0.85 0.15 1" mass="0.05"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="button_box" body2="button"/>
  </contact>
</mujoco>
