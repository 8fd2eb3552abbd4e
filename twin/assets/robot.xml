<!--
  Manway mobile manipulator: differential-drive AMR stand-in, Doosan M1013 arm built from
  its published modified-DH table (testbed.md), OnRobot VGC10 suction gripper and an
  Intel RealSense D435i on the tool. Link frames are the DH frames; collision geometry is
  capsules fitted (tools/fit_envelope.py) to enclose the maker's link surfaces with a
  4 mm margin; link masses are the published ones, inertias follow from the capsules.
-->
<mujoco model="manway_robot">
  <default>
    <default class="robot">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" material="arm_white"/>
      </default>
      <default class="collision">
        <geom group="3" rgba="0.9 0.4 0.1 0.35" contype="1" conaffinity="1"/>
      </default>
      <default class="arm_joint">
        <joint axis="0 0 1" damping="2" frictionloss="0.5"/>
      </default>
      <default class="servo">
        <position kp="24000" kv="900"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="arm_white" rgba="0.92 0.93 0.94 1" specular="0.4" shininess="0.5"/>
    <material name="arm_cap" rgba="0.22 0.36 0.52 1" specular="0.3"/>
    <material name="amr_body" rgba="0.95 0.72 0.12 1" specular="0.2"/>
    <material name="amr_dark" rgba="0.12 0.12 0.13 1"/>
    <material name="gripper_grey" rgba="0.35 0.37 0.40 1" specular="0.4"/>
    <material name="cup_black" rgba="0.05 0.05 0.05 1"/>
    <material name="camera_grey" rgba="0.55 0.57 0.6 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="robot">
      <joint name="base_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="base_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="0"/>
      <site name="base_center" size="0.01"/>
      <geom name="deck" class="collision" type="box" pos="0 0 0.2" size="0.4 0.3 0.15" mass="140"/>
      <geom class="visual" type="box" pos="0 0 0.2" size="0.4 0.3 0.15" material="amr_body"/>
      <geom class="visual" type="box" pos="0 0 0.352" size="0.38 0.28 0.003" material="amr_dark"/>
      <geom name="wheel_left" class="visual" type="cylinder" pos="0 0.25 0.1" size="0.1 0.03" zaxis="0 1 0" material="amr_dark"/>
      <geom name="wheel_right" class="visual" type="cylinder" pos="0 -0.25 0.1" size="0.1 0.03" zaxis="0 1 0" material="amr_dark"/>
      <geom class="visual" type="sphere" pos="0.3 0 0.05" size="0.05" material="amr_dark"/>
      <geom class="visual" type="sphere" pos="-0.3 0 0.05" size="0.05" material="amr_dark"/>
      <geom class="visual" type="cylinder" pos="0.33 0 0.37" size="0.04 0.02" material="amr_dark"/>
      <geom name="pedestal" class="collision" type="cylinder" pos="0.2 0 0.55" size="0.1 0.2" mass="15"/>
      <geom class="visual" type="cylinder" pos="0.2 0 0.55" size="0.1 0.2" material="amr_dark"/>

      <body name="arm_base" pos="0.2 0 0.75">
        <geom name="link_0_c" class="collision" type="capsule" fromto="0.0095 0.0458 0.0060 -0.0483 -0.2685 0.0044" size="0.1096" mass="4.12"/>
        <geom class="visual" type="cylinder" pos="0 0 0.05" size="0.1 0.05" material="arm_white"/>
        <geom class="visual" type="cylinder" fromto="0 0 0 -0.04 -0.27 0" size="0.035" material="amr_dark"/>

        <body name="link_1" pos="0 0 0.1525">
          <joint name="joint_1" class="arm_joint" range="-6.28319 6.28319" armature="1.2" actuatorfrcrange="-346 346" actuatorgravcomp="true"/>
          <geom name="link_1_c" class="collision" type="capsule" fromto="-0.0010 0.0230 -0.0548 -0.0008 0.0296 0.0337" size="0.1116" mass="7.8"/>
          <geom class="visual" type="cylinder" fromto="0 0 -0.1 0 0 0.03" size="0.095"/>
          <geom class="visual" type="cylinder" fromto="0 -0.05 0 0 0.115 0" size="0.098" material="arm_cap"/>

          <body name="link_2" pos="0 0.0345 0" quat="0.5 -0.5 -0.5 -0.5">
            <joint name="joint_2" class="arm_joint" range="-6.28319 6.28319" armature="1.2" actuatorfrcrange="-346 346" actuatorgravcomp="true"/>
            <geom name="link_2_c0" class="collision" type="capsule" fromto="0.0000 -0.0012 0.1661 0.0243 -0.0012 0.1661" size="0.1289" mass="5.15"/>
            <geom name="link_2_c1" class="collision" type="capsule" fromto="0.1326 -0.0004 0.1631 0.5192 -0.0004 0.1631" size="0.0555" mass="2.24"/>
            <geom name="link_2_c2" class="collision" type="capsule" fromto="0.6008 -0.0003 0.1691 0.6200 -0.0003 0.1691" size="0.1132" mass="3.44"/>
            <geom class="visual" type="cylinder" fromto="0 0 0.06 0 0 0.27" size="0.105" material="arm_cap"/>
            <geom class="visual" type="capsule" fromto="0.1 0 0.165 0.52 0 0.165" size="0.05"/>
            <geom class="visual" type="cylinder" fromto="0.62 0 0.07 0.62 0 0.27" size="0.095"/>

            <body name="link_3" pos="0.62 0 0" quat="0.70710678 0 0 0.70710678">
              <joint name="joint_3" class="arm_joint" range="-2.79253 2.79253" armature="0.6" actuatorfrcrange="-163 163" actuatorgravcomp="true"/>
              <geom name="link_3_c" class="collision" type="capsule" fromto="0.0004 0.0314 0.0356 0.0006 -0.0406 0.0215" size="0.0877" mass="3.68"/>
              <geom class="visual" type="cylinder" fromto="0 -0.05 0 0 0.09 0" size="0.075" material="arm_cap"/>

              <body name="link_4" pos="0 -0.559 0" quat="0.70710678 0.70710678 0 0">
                <joint name="joint_4" class="arm_joint" range="-6.28319 6.28319" armature="0.15" actuatorfrcrange="-50 50" actuatorgravcomp="true"/>
                <geom name="link_4_c0" class="collision" type="capsule" fromto="0.0000 0.1476 -0.1097 -0.0000 -0.0064 -0.4349" size="0.0730" mass="2.73"/>
                <geom name="link_4_c1" class="collision" type="capsule" fromto="0.0005 0.1067 -0.0157 0.0005 0.1780 -0.0157" size="0.0754" mass="1.09"/>
                <geom class="visual" type="capsule" fromto="0 0.0 -0.09 0 0 -0.43" size="0.062"/>
                <geom class="visual" type="capsule" fromto="0 0.10 -0.016 0 0.175 -0.016" size="0.066" material="arm_cap"/>

                <body name="link_5" quat="0.70710678 -0.70710678 0 0">
                  <joint name="joint_5" class="arm_joint" range="-6.28319 6.28319" armature="0.15" actuatorfrcrange="-50 50" actuatorgravcomp="true"/>
                  <geom name="link_5_c" class="collision" type="capsule" fromto="-0.0005 -0.0263 0.0230 -0.0005 0.0346 0.0230" size="0.0798" mass="2.82"/>
                  <geom class="visual" type="cylinder" fromto="0 -0.04 0.02 0 0.045 0.02" size="0.07" material="arm_cap"/>

                  <body name="link_6" pos="0 -0.121 0" quat="0.70710678 0.70710678 0 0">
                    <joint name="joint_6" class="arm_joint" range="-6.28319 6.28319" armature="0.15" actuatorfrcrange="-50 50" actuatorgravcomp="true"/>
                    <geom name="link_6_c" class="collision" type="capsule" fromto="-0.0002 0.0004 -0.0355 -0.0002 0.0004 -0.0342" size="0.0550" mass="1.16"/>
                    <geom class="visual" type="cylinder" fromto="0 0 -0.06 0 0 0" size="0.048" material="arm_cap"/>
                    <site name="flange" size="0.008"/>

                    <body name="gripper">
                      <geom name="vgc10_body" class="collision" type="box" pos="0 0 0.045" size="0.05 0.05 0.045" mass="0.8"/>
                      <geom class="visual" type="box" pos="0 0 0.045" size="0.05 0.05 0.045" material="gripper_grey"/>
                      <geom name="cup_0" class="collision" type="cylinder" pos="0.03 0.03 0.1" size="0.012 0.01" mass="0.005"/>
                      <geom name="cup_1" class="collision" type="cylinder" pos="-0.03 0.03 0.1" size="0.012 0.01" mass="0.005"/>
                      <geom name="cup_2" class="collision" type="cylinder" pos="-0.03 -0.03 0.1" size="0.012 0.01" mass="0.005"/>
                      <geom name="cup_3" class="collision" type="cylinder" pos="0.03 -0.03 0.1" size="0.012 0.01" mass="0.005"/>
                      <geom class="visual" type="cylinder" pos="0.03 0.03 0.1" size="0.012 0.01" material="cup_black"/>
                      <geom class="visual" type="cylinder" pos="-0.03 0.03 0.1" size="0.012 0.01" material="cup_black"/>
                      <geom class="visual" type="cylinder" pos="-0.03 -0.03 0.1" size="0.012 0.01" material="cup_black"/>
                      <geom class="visual" type="cylinder" pos="0.03 -0.03 0.1" size="0.012 0.01" material="cup_black"/>
                      <site name="tcp" pos="0 0 0.11" size="0.01" rgba="1 0.2 0.2 1"/>
                      <!-- The held dam as the collision query sees it; inert in the physics (bit 8
                           is nobody else's), but collidable, so that MuJoCo's bounding volume
                           of the gripper covers it when the query switches it on. -->
                      <geom name="held_dam" type="box" pos="0 0 0.125" size="0.125 0.09 0.015" contype="8" conaffinity="8" group="5" density="0" rgba="0 0 0 0"/>
                      <!-- D435i on the side of the gripper, looking along the tool axis (+z). -->
                      <body name="d435" pos="0 -0.07 0.05">
                        <geom name="d435_case" class="collision" type="box" size="0.045 0.0125 0.0125" mass="0.072"/>
                        <geom class="visual" type="box" size="0.045 0.0125 0.0125" material="camera_grey"/>
                        <camera name="d435_depth" pos="-0.0175 0 0.0125" xyaxes="1 0 0 0 -1 0"
                                resolution="1280 720" focalpixel="674.6 649.5" principalpixel="0 0" sensorsize="0.00384 0.00216"/>
                        <camera name="d435_color" pos="0.0150 0 0.0125" xyaxes="1 0 0 0 -1 0"
                                resolution="1280 720" focal="0.0041928 0.0042207" principalpixel="0 0" sensorsize="0.00576 0.00324"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="servo_1" class="servo" joint="joint_1" kp="24000" kv="900"/>
    <position name="servo_2" class="servo" joint="joint_2" kp="24000" kv="900"/>
    <position name="servo_3" class="servo" joint="joint_3" kp="12000" kv="450"/>
    <position name="servo_4" class="servo" joint="joint_4" kp="3000" kv="80"/>
    <position name="servo_5" class="servo" joint="joint_5" kp="3000" kv="80"/>
    <position name="servo_6" class="servo" joint="joint_6" kp="1500" kv="40"/>
    <velocity name="drive_x" joint="base_x" kv="20000"/>
    <velocity name="drive_y" joint="base_y" kv="20000"/>
    <velocity name="drive_yaw" joint="base_yaw" kv="8000"/>
  </actuator>
</mujoco>
