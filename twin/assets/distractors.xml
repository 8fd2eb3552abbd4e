<!--
  The distractor set of the plant-like scene (`scene_distractors.xml`): tools, cables, a
  second structure and occluders that a real channel-head platform holds, plus wall
  textures the compartment can be given. Every object is a mocap body parked under the
  floor; `twin.distractors` lays them out from a seed (never where the robot works) or
  puts an occluder in front of the wall. Solid objects collide like the compartment
  (group 1, contype 2): the physics' contact monitor sees a touch, and the man-way guard
  sees them; cables lie flat on the floor and do not collide (the base drives over them).
-->
<mujoco model="manway_distractors">
  <default>
    <default class="distractor">
      <geom group="1" contype="2" conaffinity="1" material="tool_grey"/>
    </default>
    <default class="cable">
      <geom group="1" contype="0" conaffinity="0" type="capsule" size="0.012" material="cable_black"/>
    </default>
  </default>

  <asset>
    <material name="tool_red" rgba="0.78 0.12 0.1 1" specular="0.3"/>
    <material name="tool_grey" rgba="0.45 0.47 0.5 1" specular="0.4"/>
    <material name="tool_black" rgba="0.08 0.08 0.09 1" specular="0.2"/>
    <material name="tool_chrome" rgba="0.8 0.82 0.85 1" specular="0.8" shininess="0.8"/>
    <material name="cable_black" rgba="0.05 0.05 0.05 1"/>
    <material name="cable_orange" rgba="0.95 0.5 0.1 1"/>
    <material name="scaffold_yellow" rgba="0.9 0.75 0.1 1" specular="0.3"/>
    <material name="cabinet_green" rgba="0.3 0.42 0.35 1" specular="0.2"/>
    <material name="bucket_blue" rgba="0.2 0.3 0.6 1"/>
    <!-- wall textures; the campaign and the training data give them to sg_steel -->
    <texture name="wall_plates" type="2d" builtin="checker" rgb1="0.62 0.64 0.67" rgb2="0.55 0.57 0.6" width="256" height="256" mark="edge" markrgb="0.25 0.25 0.27"/>
    <texture name="wall_rust" type="2d" builtin="flat" rgb1="0.5 0.3 0.16" rgb2="0.4 0.22 0.1" width="256" height="256" random="0.35" mark="random" markrgb="0.3 0.14 0.06"/>
    <texture name="wall_brushed" type="2d" builtin="flat" rgb1="0.7 0.71 0.73" rgb2="0.6 0.61 0.63" width="256" height="256" random="0.2" mark="random" markrgb="0.88 0.88 0.9"/>
    <texture name="wall_tiles" type="2d" builtin="flat" rgb1="0.8 0.8 0.77" rgb2="0.8 0.8 0.77" width="256" height="256" mark="cross" markrgb="0.3 0.3 0.3"/>
    <texture name="wall_checker" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.07 0.07 0.07" width="256" height="256"/>
    <texture name="wall_gradient" type="2d" builtin="gradient" rgb1="0.9 0.85 0.6" rgb2="0.15 0.2 0.35" width="256" height="256"/>
    <texture name="wall_hazard" type="2d" builtin="checker" rgb1="0.95 0.8 0.1" rgb2="0.1 0.1 0.1" width="256" height="256" mark="edge" markrgb="0.5 0.5 0.5"/>
  </asset>

  <worldbody>
    <!-- tools on the floor -->
    <body name="toolbox" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="box" pos="0 0 0.11" size="0.23 0.11 0.11" material="tool_red"/>
      <geom class="distractor" type="capsule" fromto="-0.12 0 0.25 0.12 0 0.25" size="0.015" material="tool_black"/>
    </body>
    <body name="bucket" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="cylinder" pos="0 0 0.16" size="0.15 0.16" material="bucket_blue"/>
    </body>
    <body name="pipe" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="capsule" fromto="-0.6 0 0.035 0.6 0 0.035" size="0.035" material="tool_chrome"/>
    </body>
    <body name="drill_case" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="box" pos="0 0 0.07" size="0.2 0.15 0.07" material="tool_black"/>
    </body>
    <body name="wrench" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="box" pos="0 0 0.008" size="0.16 0.025 0.008" material="tool_chrome"/>
    </body>
    <!-- cables: chains of capsules lying on the floor -->
    <body name="cable_a" mocap="true" pos="0 0 -5">
      <geom class="cable" fromto="-0.9 0 0.012 -0.5 0.12 0.012"/>
      <geom class="cable" fromto="-0.5 0.12 0.012 -0.1 0.08 0.012"/>
      <geom class="cable" fromto="-0.1 0.08 0.012 0.3 -0.08 0.012"/>
      <geom class="cable" fromto="0.3 -0.08 0.012 0.7 -0.1 0.012"/>
      <geom class="cable" fromto="0.7 -0.1 0.012 1.1 0.05 0.012"/>
    </body>
    <body name="cable_b" mocap="true" pos="0 0 -5">
      <geom class="cable" fromto="-0.7 0 0.012 -0.3 -0.15 0.012" material="cable_orange"/>
      <geom class="cable" fromto="-0.3 -0.15 0.012 0.1 -0.05 0.012" material="cable_orange"/>
      <geom class="cable" fromto="0.1 -0.05 0.012 0.45 0.15 0.012" material="cable_orange"/>
      <geom class="cable" fromto="0.45 0.15 0.012 0.8 0.1 0.012" material="cable_orange"/>
    </body>
    <!-- a second structure: a steel panel like the compartment's wall (no man-way) ... -->
    <body name="panel" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="box" pos="0 0 0.9" size="0.04 0.7 0.85" material="sg_steel"/>
      <geom class="distractor" type="box" pos="0.25 0 0.03" size="0.25 0.5 0.03" material="tool_grey"/>
    </body>
    <!-- ... and a scaffold tower -->
    <body name="scaffold" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="capsule" fromto="-0.5 -0.35 0 -0.5 -0.35 2.0" size="0.025" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="0.5 -0.35 0 0.5 -0.35 2.0" size="0.025" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="-0.5 0.35 0 -0.5 0.35 2.0" size="0.025" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="0.5 0.35 0 0.5 0.35 2.0" size="0.025" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="-0.5 -0.35 0.6 0.5 -0.35 0.6" size="0.02" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="-0.5 0.35 0.6 0.5 0.35 0.6" size="0.02" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="-0.5 -0.35 1.9 0.5 -0.35 1.9" size="0.02" material="scaffold_yellow"/>
      <geom class="distractor" type="capsule" fromto="-0.5 0.35 1.9 0.5 0.35 1.9" size="0.02" material="scaffold_yellow"/>
      <geom class="distractor" type="box" pos="0 0 1.2" size="0.5 0.35 0.02" material="tool_grey"/>
    </body>
    <!-- occluders that can stand in front of the wall: a cabinet and a column -->
    <body name="cabinet" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="box" pos="0 0 0.75" size="0.22 0.3 0.75" material="cabinet_green"/>
    </body>
    <body name="column" mocap="true" pos="0 0 -5">
      <geom class="distractor" type="cylinder" pos="0 0 1.1" size="0.12 1.1" material="tool_grey"/>
    </body>
  </worldbody>
</mujoco>
