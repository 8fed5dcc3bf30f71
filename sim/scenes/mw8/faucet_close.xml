<!-- mw8/faucet-close: a faucet whose lever turns about the vertical axis; close = turn it
     clockwise (lever end to -x). Success: lever angle <= -1.0 rad. -->
<mujoco model="faucet-close">
  <include file="../common/base.xml"/>
  <worldbody>
    <body name="faucet" pos="0 0.78 0">
      <geom name="faucet_base" type="cylinder" pos="0 0 0.06" size="0.03 0.06" rgba="0.7 0.7 0.75 1"/>
      <geom name="faucet_spout" class="visual" type="capsule" fromto="0 0 0.1 0 0.1 0.1" size="0.012" rgba="0.7 0.7 0.75 1"/>
      <body name="lever" pos="0 0 0.135">
        <joint name="lever" type="hinge" axis="0 0 1" range="-1.6 1.6" limited="true" damping="0.15"/>
        <geom name="lever_hub" type="cylinder" size="0.025 0.012" rgba="0.2 0.2 0.7 1" mass="0.05"/>
        <geom name="lever_arm" type="capsule" fromto="0 0 0 0 -0.11 0" size="0.011" rgba="0.2 0.2 0.7 1" mass="0.03"/>
        <geom name="lever_knob" type="sphere" pos="0 -0.115 0" size="0.017" rgba="0.85 0.15 0.15 1" mass="0.01"/>
        <site name="lever_end" pos="0 -0.115 0" size="0.005" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="faucet" body2="lever"/>
  </contact>
</mujoco>
