<!--
  The Manway testbed: the mobile manipulator in front of the simplified steam-generator
  compartment, with the nozzle dam segment on its stand. Loadable on its own:
  `python -m mujoco.viewer --mjcf twin/assets/scene.xml`.
-->
<mujoco model="manway_testbed">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <size memory="8M"/>
  <statistic center="1.4 0 0.8" extent="3.0"/>
  <visual>
    <global offwidth="1920" offheight="1080" azimuth="-140" elevation="-25"/>
    <quality shadowsize="2048"/>
    <map znear="0.01" zfar="30"/>
    <headlight diffuse="0.3 0.3 0.3" ambient="0.25 0.25 0.25" specular="0 0 0"/>
  </visual>

  <default>
    <default class="wall">
      <geom material="sg_steel" group="1" contype="2" conaffinity="1" margin="0"/>
    </default>
    <default class="rim">
      <geom material="sg_rim" group="1" contype="2" conaffinity="1"/>
    </default>
    <default class="seat">
      <geom material="sg_seat" group="1" contype="2" conaffinity="1"/>
    </default>
    <default class="stand">
      <geom material="stand_blue" group="1" contype="2" conaffinity="1"/>
    </default>
    <default class="marking">
      <geom material="nozzle_dark" group="2" contype="0" conaffinity="0"/>
    </default>
    <!-- a segment already seated (a static slot of the compartment, twin.assets_gen) -->
    <default class="seated">
      <geom material="dam_orange" group="1" contype="2" conaffinity="1"/>
    </default>
    <default class="part">
      <geom material="dam_orange" contype="1" conaffinity="3" friction="0.8 0.02 0.001"/>
    </default>
  </default>

  <include file="robot.xml"/>
  <include file="compartment.xml"/>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.42 0.44 0.46" rgb2="0.36 0.38 0.40" width="512" height="512" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8" reflectance="0.05"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.62 0.7" rgb2="0.15 0.17 0.2" width="256" height="256"/>
    <texture name="steel_tex" type="2d" builtin="flat" rgb1="0.62 0.66 0.7" rgb2="0.5 0.54 0.58" width="256" height="256" random="0.08" mark="random" markrgb="0.7 0.72 0.75"/>
    <material name="sg_steel" texture="steel_tex" rgba="0.75 0.78 0.82 1" specular="0.3"/>
    <material name="sg_rim" rgba="0.85 0.62 0.18 1" specular="0.3"/>
    <material name="sg_seat" rgba="0.55 0.58 0.62 1"/>
    <material name="nozzle_dark" rgba="0.08 0.08 0.1 1"/>
    <material name="stand_blue" rgba="0.2 0.35 0.65 1"/>
    <material name="dam_orange" rgba="0.95 0.45 0.1 1" specular="0.3"/>
  </asset>

  <worldbody>
    <light name="key_light" pos="1.5 -2.0 4.0" dir="0.1 0.4 -1" directional="false" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill_light" pos="-1.0 2.0 3.0" dir="0.3 -0.4 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor_mat" contype="2" conaffinity="1"/>
    <!-- Fault injection: a foreign object (a tool left behind) that a campaign can move into
         the man-way after planning; parked under the floor, where nothing touches it. -->
    <body name="intruder" mocap="true" pos="0 0 -5">
      <geom name="intruder" type="box" size="0.04 0.04 0.04" rgba="0.85 0.1 0.1 1" group="1" contype="2" conaffinity="1"/>
    </body>
    <camera name="overview" pos="-1.6 -3.2 2.9" xyaxes="0.83 -0.56 0 0.27 0.40 0.88" fovy="50"/>
    <body name="dam" pos="2.15 -0.8 0.565">
      <freejoint name="dam_free"/>
      <geom name="dam_plate" class="part" type="box" size="0.125 0.09 0.015" mass="2.5"/>
      <site name="dam_grip" pos="0 0 0.015" size="0.01"/>
    </body>
  </worldbody>

  <equality>
    <weld name="suction" body1="gripper" body2="dam" active="false" solref="0.004 1"/>
    <weld name="seat_lock" body1="nozzle_seat" body2="dam" active="false" solref="0.004 1"/>
  </equality>

  <keyframe>
    <!-- qpos: base x y yaw, joints 1-6, dam free joint (on its stand, nominal layout) -->
    <key name="home" qpos="-0.7 0 0 0.000000 -0.349066 2.443461 0.000000 -0.349066 -1.570796 2.15 -0.8 0.5651 1 0 0 0"/>
    <key name="stow" qpos="-0.7 0 0 0.000000 -0.698132 2.617994 0.000000 -0.349066 -1.570796 2.15 -0.8 0.5651 1 0 0 0"/>
    <key name="perceive" qpos="-0.7 0 0 0.000000 -0.349066 2.443461 0.000000 -0.174533 -1.570796 2.15 -0.8 0.5651 1 0 0 0"/>
    <!-- the wrist camera looks at the front-left corner of the robot's own deck (three faces
         and the floor around): the reference that the camera check fits (perception/camcheck.py) -->
    <key name="camera_check" qpos="-0.7 0 0 0.67 0.47 1.88 0.01 1.19 -3.12 2.15 -0.8 0.5651 1 0 0 0"/>
  </keyframe>

  <contact>
    <exclude body1="base" body2="arm_base"/>
    <exclude body1="base" body2="link_1"/>
    <exclude body1="arm_base" body2="link_2"/>
    <exclude body1="link_4" body2="link_6"/>
    <exclude body1="link_4" body2="gripper"/>
    <exclude body1="link_5" body2="gripper"/>
    <!-- The seat face is the nozzle opening: a dam that is not locked to it falls. -->
    <exclude body1="nozzle_seat" body2="dam"/>
  </contact>
</mujoco>
