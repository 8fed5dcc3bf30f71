<!-- Shared by every Sieve scene: physics options, rendering quality, textures and materials
     (the training set and the evaluation-only set of backgrounds), the table, floor and back
     wall, lights, the front camera, the mocap-driven two-finger gripper with its wrist camera,
     and static distractor objects parked out of sight until a layout perturbation places them.
     Units: metres, kilograms, seconds. The table top is the plane z = 0; the robot stands at y = 0
     and faces +y. -->
<mujoco>
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.0025" gravity="0 0 -9.81" cone="pyramidal" impratio="1"/>
  <size njmax="600" nconmax="200"/>
  <visual>
    <global offwidth="512" offheight="512" fovy="55"/>
    <quality shadowsize="256" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="10"/>
  </visual>
  <default>
    <geom friction="1 0.005 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001" condim="3"/>
    <joint damping="0.5" armature="0.001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="finger">
      <geom friction="2 0.01 0.001" condim="4" rgba="0.2 0.2 0.22 1"/>
    </default>
  </default>
  <asset>
    <!-- training backgrounds (also used by training randomisation) -->
    <texture name="tex_table_train0" type="2d" builtin="flat" rgb1="0.55 0.42 0.30" width="64" height="64" mark="random" random="0.05" markrgb="0.45 0.33 0.22"/>
    <texture name="tex_table_train1" type="2d" builtin="flat" rgb1="0.62 0.50 0.36" width="64" height="64" mark="random" random="0.05" markrgb="0.52 0.40 0.28"/>
    <texture name="tex_table_train2" type="2d" builtin="flat" rgb1="0.50 0.48 0.46" width="64" height="64" mark="random" random="0.04" markrgb="0.42 0.40 0.38"/>
    <texture name="tex_floor_train0" type="2d" builtin="checker" rgb1="0.30 0.30 0.32" rgb2="0.24 0.24 0.26" width="64" height="64"/>
    <texture name="tex_floor_train1" type="2d" builtin="checker" rgb1="0.34 0.31 0.28" rgb2="0.27 0.25 0.23" width="64" height="64"/>
    <!-- evaluation-only backgrounds: never seen in training -->
    <texture name="tex_table_eval0" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.15 0.15 0.15" width="64" height="64"/>
    <texture name="tex_table_eval1" type="2d" builtin="checker" rgb1="0.20 0.35 0.75" rgb2="0.85 0.88 0.95" width="64" height="64"/>
    <texture name="tex_table_eval2" type="2d" builtin="flat" rgb1="0.15 0.45 0.20" width="64" height="64" mark="random" random="0.3" markrgb="0.9 0.9 0.3"/>
    <texture name="tex_table_eval3" type="2d" builtin="gradient" rgb1="0.80 0.30 0.30" rgb2="0.20 0.05 0.30" width="64" height="64"/>
    <texture name="tex_table_eval4" type="2d" builtin="checker" rgb1="0.95 0.75 0.20" rgb2="0.45 0.20 0.05" width="64" height="64" mark="edge" markrgb="0 0 0"/>
    <texture name="tex_table_eval5" type="2d" builtin="flat" rgb1="0.92 0.92 0.92" width="64" height="64" mark="random" random="0.5" markrgb="0.1 0.1 0.1"/>
    <texture name="tex_floor_eval0" type="2d" builtin="checker" rgb1="0.80 0.10 0.10" rgb2="0.95 0.95 0.95" width="64" height="64"/>
    <texture name="tex_floor_eval1" type="2d" builtin="gradient" rgb1="0.10 0.60 0.70" rgb2="0.05 0.05 0.20" width="64" height="64"/>
    <texture name="tex_floor_eval2" type="2d" builtin="flat" rgb1="0.65 0.55 0.10" width="64" height="64" mark="random" random="0.4" markrgb="0.2 0.1 0.0"/>
    <texture name="tex_floor_eval3" type="2d" builtin="checker" rgb1="0.05 0.05 0.05" rgb2="0.55 0.25 0.75" width="64" height="64"/>
    <texture name="tex_floor_eval4" type="2d" builtin="checker" rgb1="0.9 0.9 0.2" rgb2="0.2 0.6 0.2" width="64" height="64" mark="cross" markrgb="1 1 1"/>
    <material name="table_train0" texture="tex_table_train0" texrepeat="4 4" specular="0.1"/>
    <material name="table_train1" texture="tex_table_train1" texrepeat="4 4" specular="0.1"/>
    <material name="table_train2" texture="tex_table_train2" texrepeat="4 4" specular="0.1"/>
    <material name="floor_train0" texture="tex_floor_train0" texrepeat="8 8"/>
    <material name="floor_train1" texture="tex_floor_train1" texrepeat="8 8"/>
    <material name="table_eval0" texture="tex_table_eval0" texrepeat="6 6"/>
    <material name="table_eval1" texture="tex_table_eval1" texrepeat="5 5"/>
    <material name="table_eval2" texture="tex_table_eval2" texrepeat="3 3"/>
    <material name="table_eval3" texture="tex_table_eval3" texrepeat="1 1"/>
    <material name="table_eval4" texture="tex_table_eval4" texrepeat="4 4"/>
    <material name="table_eval5" texture="tex_table_eval5" texrepeat="3 3"/>
    <material name="floor_eval0" texture="tex_floor_eval0" texrepeat="8 8"/>
    <material name="floor_eval1" texture="tex_floor_eval1" texrepeat="1 1"/>
    <material name="floor_eval2" texture="tex_floor_eval2" texrepeat="4 4"/>
    <material name="floor_eval3" texture="tex_floor_eval3" texrepeat="8 8"/>
    <material name="floor_eval4" texture="tex_floor_eval4" texrepeat="6 6"/>
    <material name="metal" rgba="0.6 0.62 0.65 1" specular="0.4" shininess="0.4"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.4 0.2 1.5" dir="-0.3 0.4 -1" diffuse="0.55 0.55 0.55" specular="0.15 0.15 0.15" castshadow="true"/>
    <light name="fill" directional="true" pos="-0.5 0.3 1.2" dir="0.4 0.3 -1" diffuse="0.25 0.25 0.25" specular="0 0 0" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0.6 -0.75" size="3 3 0.1" material="floor_train0"/>
    <geom name="wall" type="box" pos="0 1.6 0.2" size="3 0.02 1.0" material="floor_train0" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0 0.6 -0.375" size="0.5 0.4 0.375" material="table_train0"/>
    <camera name="front" mode="fixed" pos="0 0.2 0.58" xyaxes="1 0 0 0 1 0.9" fovy="52"/>
    <!-- mocap target; the action moves it by at most 1 cm per step -->
    <body name="mocap" mocap="true" pos="0 0.45 0.25"/>
    <body name="hand" pos="0 0.45 0.25">
      <freejoint name="hand_free"/>
      <geom name="palm" type="box" size="0.045 0.012 0.012" rgba="0.75 0.75 0.78 1" mass="0.3"/>
      <geom name="wrist" class="visual" type="cylinder" pos="0 0 0.04" size="0.015 0.03" rgba="0.35 0.35 0.38 1" mass="0.05"/>
      <site name="tcp" pos="0 0 -0.052" size="0.004" rgba="1 0 0 0" group="3"/>
      <camera name="wrist" mode="fixed" pos="0 -0.03 -0.018" xyaxes="1 0 0 0 1 0.6" fovy="80"/>
      <body name="finger_l" pos="-0.038 0 -0.036">
        <joint name="finger_l" type="slide" axis="1 0 0" range="0 0.03" limited="true" damping="12"/>
        <geom name="finger_l" class="finger" type="box" size="0.005 0.012 0.024" mass="0.03"/>
      </body>
      <body name="finger_r" pos="0.038 0 -0.036">
        <joint name="finger_r" type="slide" axis="-1 0 0" range="0 0.03" limited="true" damping="12"/>
        <geom name="finger_r" class="finger" type="box" size="0.005 0.012 0.024" mass="0.03"/>
      </body>
    </body>
    <!-- distractors: static, parked below the floor until a layout perturbation moves them -->
    <body name="distractor0" pos="0 0 -2"><geom type="box" size="0.025 0.025 0.03" rgba="0.9 0.5 0.1 1"/></body>
    <body name="distractor1" pos="0 0 -2"><geom type="cylinder" size="0.025 0.04" rgba="0.6 0.2 0.8 1"/></body>
    <body name="distractor2" pos="0 0 -2"><geom type="sphere" size="0.03" rgba="0.1 0.8 0.8 1"/></body>
    <body name="distractor3" pos="0 0 -2"><geom type="box" size="0.04 0.02 0.02" rgba="0.95 0.95 0.2 1"/></body>
  </worldbody>
  <equality>
    <weld name="mocap_weld" body1="mocap" body2="hand" solref="0.01 1"/>
  </equality>
  <contact>
    <exclude body1="hand" body2="finger_l"/>
    <exclude body1="hand" body2="finger_r"/>
  </contact>
  <actuator>
    <position name="finger_l" joint="finger_l" kp="500" ctrlrange="0 0.03" ctrllimited="true"/>
    <position name="finger_r" joint="finger_r" kp="500" ctrlrange="0 0.03" ctrllimited="true"/>
  </actuator>
</mujoco>
