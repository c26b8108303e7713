<!--
  primo's T-Rex: a 20-body, 54.5 kg, 1.66 m theropod matching the MCP paper's Table 3 (Peng et
  al. 2019): 55 DoF (free root + 49 hinges), 49 position actuators, state 1 + 13 x 20 = 261.
  Our own design (the paper's model is not published): z-up, metres, x forward, y left.

  Bodies (hinges): root = pelvis (free), torso (3), neck1 (3), neck2 (3), head (3), right_arm /
  left_arm (3 each), tail1..tail5 (3 each), and per leg thigh (3, hip), shin (1, knee),
  metatarsus (1, ankle), toe (3, the foot on the ground): 9 x 3 + 2 x 3 + 2 x (3 + 1 + 1 + 3) = 49.
  Joint conventions are the humanoid's: a spherical joint is three hinges J_y (about -y, the
  keyframe frame's z), J_x, J_z; a revolute one is one hinge about -y; body frames are unrotated.
  As the humanoid's (and DeepMimic's), only the revolute joints (knees, ankles) have hard limits;
  a spherical joint's ranges bound its PD targets (ctrlrange) and the retargeter, not the physics.

  Rest pose (all hinges 0): body horizontal with the hip at 1.02 m, neck raised so the top of the
  head is 1.66 m, a long tail sloping slightly down for balance, digitigrade zig-zag legs (femur
  forward, tibia back, metatarsus forward) standing on flat toe boxes whose bottoms are at z = 0.
  The ankles and toe joints sit close under the centre of mass (x ~0.107 m), so standing needs
  little torque and the character stands with its PD targets at zero.

  Self-collision is off (contype 2, conaffinity 1 collides only with the ground). Gains: see
  trex.py. Torque limits (forcerange) and ctrlrange = joint range are in the actuator list.
-->
<mujoco model="trex">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0016666667" integrator="implicitfast"/>
  <default>
    <joint type="hinge" damping="0" armature="0.01" limited="false"/>
    <geom contype="2" conaffinity="1" condim="3" friction="0.9 0.005 0.0001" rgba="0.45 0.6 0.4 1"/>
    <position forcelimited="true" ctrllimited="true"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2"/>
    <body name="root" pos="0 0 1.02">
      <freejoint name="root"/>
      <!-- The pelvis: hips, spine and tail hang from it. -->
      <geom name="root" type="ellipsoid" size="0.17 0.13 0.13" pos="0 0 0.02" mass="10"/>
      <!-- Spine, S-raised neck and head; the head's top is the standing height. -->
      <body name="torso" pos="0.12 0 0.04">
        <joint name="torso_y" axis="0 -1 0" range="-0.6 0.6"/>
        <joint name="torso_x" axis="1 0 0" range="-0.4 0.4"/>
        <joint name="torso_z" axis="0 0 1" range="-0.6 0.6"/>
        <geom name="torso" type="capsule" size="0.14" fromto="0.02 0 0 0.3 0 0.1" mass="12"/>
        <body name="neck1" pos="0.36 0 0.12">
          <joint name="neck1_y" axis="0 -1 0" range="-0.8 0.8"/>
          <joint name="neck1_x" axis="1 0 0" range="-0.5 0.5"/>
          <joint name="neck1_z" axis="0 0 1" range="-0.8 0.8"/>
          <geom name="neck1" type="capsule" size="0.065" fromto="0 0 0 0.07 0 0.17" mass="2"/>
          <body name="neck2" pos="0.07 0 0.17">
            <joint name="neck2_y" axis="0 -1 0" range="-0.8 0.8"/>
            <joint name="neck2_x" axis="1 0 0" range="-0.5 0.5"/>
            <joint name="neck2_z" axis="0 0 1" range="-0.8 0.8"/>
            <geom name="neck2" type="capsule" size="0.055" fromto="0 0 0 0.05 0 0.17" mass="1.5"/>
            <body name="head" pos="0.05 0 0.17">
              <joint name="head_y" axis="0 -1 0" range="-0.8 0.8"/>
              <joint name="head_x" axis="1 0 0" range="-0.5 0.5"/>
              <joint name="head_z" axis="0 0 1" range="-0.8 0.8"/>
              <geom name="head" type="ellipsoid" size="0.16 0.09 0.09" pos="0.1 0 0.05" mass="3"/>
            </body>
          </body>
        </body>
        <!-- Vestigial forelimbs; x and z ranges mirror between the sides. -->
        <body name="right_arm" pos="0.24 -0.13 -0.06">
          <joint name="right_arm_y" axis="0 -1 0" range="-1 1.5"/>
          <joint name="right_arm_x" axis="1 0 0" range="-1 0.5"/>
          <joint name="right_arm_z" axis="0 0 1" range="-0.8 0.8"/>
          <geom name="right_arm" type="capsule" size="0.025" fromto="0 0 0 0.1 0 -0.12" mass="0.3"/>
        </body>
        <body name="left_arm" pos="0.24 0.13 -0.06">
          <joint name="left_arm_y" axis="0 -1 0" range="-1 1.5"/>
          <joint name="left_arm_x" axis="1 0 0" range="-0.5 1"/>
          <joint name="left_arm_z" axis="0 0 1" range="-0.8 0.8"/>
          <geom name="left_arm" type="capsule" size="0.025" fromto="0 0 0 0.1 0 -0.12" mass="0.3"/>
        </body>
      </body>
      <!-- The tail: five tapering segments, the counterweight of the body ahead of the hips. -->
      <body name="tail1" pos="-0.15 0 0.02">
        <joint name="tail1_y" axis="0 -1 0" range="-0.5 0.5"/>
        <joint name="tail1_x" axis="1 0 0" range="-0.3 0.3"/>
        <joint name="tail1_z" axis="0 0 1" range="-0.6 0.6"/>
        <geom name="tail1" type="capsule" size="0.09" fromto="0 0 0 -0.24 0 -0.01" mass="3"/>
        <body name="tail2" pos="-0.24 0 -0.01">
          <joint name="tail2_y" axis="0 -1 0" range="-0.5 0.5"/>
          <joint name="tail2_x" axis="1 0 0" range="-0.3 0.3"/>
          <joint name="tail2_z" axis="0 0 1" range="-0.6 0.6"/>
          <geom name="tail2" type="capsule" size="0.07" fromto="0 0 0 -0.21 0 -0.02" mass="2"/>
          <body name="tail3" pos="-0.21 0 -0.02">
            <joint name="tail3_y" axis="0 -1 0" range="-0.5 0.5"/>
            <joint name="tail3_x" axis="1 0 0" range="-0.3 0.3"/>
            <joint name="tail3_z" axis="0 0 1" range="-0.6 0.6"/>
            <geom name="tail3" type="capsule" size="0.055" fromto="0 0 0 -0.19 0 -0.03" mass="1.2"/>
            <body name="tail4" pos="-0.19 0 -0.03">
              <joint name="tail4_y" axis="0 -1 0" range="-0.5 0.5"/>
              <joint name="tail4_x" axis="1 0 0" range="-0.3 0.3"/>
              <joint name="tail4_z" axis="0 0 1" range="-0.6 0.6"/>
              <geom name="tail4" type="capsule" size="0.04" fromto="0 0 0 -0.17 0 -0.03" mass="0.7"/>
              <body name="tail5" pos="-0.17 0 -0.03">
                <joint name="tail5_y" axis="0 -1 0" range="-0.5 0.5"/>
                <joint name="tail5_x" axis="1 0 0" range="-0.3 0.3"/>
                <joint name="tail5_z" axis="0 0 1" range="-0.6 0.6"/>
                <geom name="tail5" type="capsule" size="0.025" fromto="0 0 0 -0.16 0 -0.03" mass="0.3"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- Legs: femur forward, tibia back, metatarsus forward (digitigrade); the toe box is the foot.
           Knees flex with negative angles, ankles with positive ones. -->
      <body name="right_thigh" pos="0.03 -0.13 -0.02">
        <joint name="right_thigh_y" axis="0 -1 0" range="-1 1.6"/>
        <joint name="right_thigh_x" axis="1 0 0" range="-0.8 0.4"/>
        <joint name="right_thigh_z" axis="0 0 1" range="-0.6 0.3"/>
        <geom name="right_thigh" type="capsule" size="0.075" fromto="0 0 0 0.115 0 -0.36" mass="5"/>
        <body name="right_shin" pos="0.12 0 -0.38">
          <joint name="right_shin" limited="true" axis="0 -1 0" range="-1.6 0.45"/>
          <geom name="right_shin" type="capsule" size="0.045" fromto="0 0 0 -0.066 0 -0.36" mass="2.5"/>
          <body name="right_metatarsus" pos="-0.07 0 -0.38">
            <joint name="right_metatarsus" limited="true" axis="0 -1 0" range="-0.3 1.6"/>
            <geom name="right_metatarsus" type="capsule" size="0.035" fromto="0 0 0 0.026 0 -0.17" mass="1"/>
            <body name="right_toe" pos="0.03 0 -0.2">
              <joint name="right_toe_y" axis="0 -1 0" range="-1 1"/>
              <joint name="right_toe_x" axis="1 0 0" range="-0.5 0.5"/>
              <joint name="right_toe_z" axis="0 0 1" range="-0.5 0.5"/>
              <geom name="right_toe" type="box" size="0.12 0.055 0.025" pos="0 0 -0.015" mass="0.6"/>
            </body>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0.03 0.13 -0.02">
        <joint name="left_thigh_y" axis="0 -1 0" range="-1 1.6"/>
        <joint name="left_thigh_x" axis="1 0 0" range="-0.4 0.8"/>
        <joint name="left_thigh_z" axis="0 0 1" range="-0.3 0.6"/>
        <geom name="left_thigh" type="capsule" size="0.075" fromto="0 0 0 0.115 0 -0.36" mass="5"/>
        <body name="left_shin" pos="0.12 0 -0.38">
          <joint name="left_shin" limited="true" axis="0 -1 0" range="-1.6 0.45"/>
          <geom name="left_shin" type="capsule" size="0.045" fromto="0 0 0 -0.066 0 -0.36" mass="2.5"/>
          <body name="left_metatarsus" pos="-0.07 0 -0.38">
            <joint name="left_metatarsus" limited="true" axis="0 -1 0" range="-0.3 1.6"/>
            <geom name="left_metatarsus" type="capsule" size="0.035" fromto="0 0 0 0.026 0 -0.17" mass="1"/>
            <body name="left_toe" pos="0.03 0 -0.2">
              <joint name="left_toe_y" axis="0 -1 0" range="-1 1"/>
              <joint name="left_toe_x" axis="1 0 0" range="-0.5 0.5"/>
              <joint name="left_toe_z" axis="0 0 1" range="-0.5 0.5"/>
              <geom name="left_toe" type="box" size="0.12 0.055 0.025" pos="0 0 -0.015" mass="0.6"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- kp, kv = kp / 10, torque limits per joint (trex.py says why); ctrlrange = the joint's range. -->
    <position joint="torso_y" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.6 0.6"/>
    <position joint="torso_x" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.4 0.4"/>
    <position joint="torso_z" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.6 0.6"/>
    <position joint="neck1_y" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.8 0.8"/>
    <position joint="neck1_x" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.5 0.5"/>
    <position joint="neck1_z" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.8 0.8"/>
    <position joint="neck2_y" kp="200" kv="20" forcerange="-50 50" ctrlrange="-0.8 0.8"/>
    <position joint="neck2_x" kp="200" kv="20" forcerange="-50 50" ctrlrange="-0.5 0.5"/>
    <position joint="neck2_z" kp="200" kv="20" forcerange="-50 50" ctrlrange="-0.8 0.8"/>
    <position joint="head_y" kp="100" kv="10" forcerange="-30 30" ctrlrange="-0.8 0.8"/>
    <position joint="head_x" kp="100" kv="10" forcerange="-30 30" ctrlrange="-0.5 0.5"/>
    <position joint="head_z" kp="100" kv="10" forcerange="-30 30" ctrlrange="-0.8 0.8"/>
    <position joint="right_arm_y" kp="30" kv="3" forcerange="-10 10" ctrlrange="-1 1.5"/>
    <position joint="right_arm_x" kp="30" kv="3" forcerange="-10 10" ctrlrange="-1 0.5"/>
    <position joint="right_arm_z" kp="30" kv="3" forcerange="-10 10" ctrlrange="-0.8 0.8"/>
    <position joint="left_arm_y" kp="30" kv="3" forcerange="-10 10" ctrlrange="-1 1.5"/>
    <position joint="left_arm_x" kp="30" kv="3" forcerange="-10 10" ctrlrange="-0.5 1"/>
    <position joint="left_arm_z" kp="30" kv="3" forcerange="-10 10" ctrlrange="-0.8 0.8"/>
    <position joint="tail1_y" kp="500" kv="50" forcerange="-150 150" ctrlrange="-0.5 0.5"/>
    <position joint="tail1_x" kp="500" kv="50" forcerange="-150 150" ctrlrange="-0.3 0.3"/>
    <position joint="tail1_z" kp="500" kv="50" forcerange="-150 150" ctrlrange="-0.6 0.6"/>
    <position joint="tail2_y" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.5 0.5"/>
    <position joint="tail2_x" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.3 0.3"/>
    <position joint="tail2_z" kp="300" kv="30" forcerange="-80 80" ctrlrange="-0.6 0.6"/>
    <position joint="tail3_y" kp="150" kv="15" forcerange="-40 40" ctrlrange="-0.5 0.5"/>
    <position joint="tail3_x" kp="150" kv="15" forcerange="-40 40" ctrlrange="-0.3 0.3"/>
    <position joint="tail3_z" kp="150" kv="15" forcerange="-40 40" ctrlrange="-0.6 0.6"/>
    <position joint="tail4_y" kp="60" kv="6" forcerange="-15 15" ctrlrange="-0.5 0.5"/>
    <position joint="tail4_x" kp="60" kv="6" forcerange="-15 15" ctrlrange="-0.3 0.3"/>
    <position joint="tail4_z" kp="60" kv="6" forcerange="-15 15" ctrlrange="-0.6 0.6"/>
    <position joint="tail5_y" kp="20" kv="2" forcerange="-5 5" ctrlrange="-0.5 0.5"/>
    <position joint="tail5_x" kp="20" kv="2" forcerange="-5 5" ctrlrange="-0.3 0.3"/>
    <position joint="tail5_z" kp="20" kv="2" forcerange="-5 5" ctrlrange="-0.6 0.6"/>
    <position joint="right_thigh_y" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-1 1.6"/>
    <position joint="right_thigh_x" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.8 0.4"/>
    <position joint="right_thigh_z" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.6 0.3"/>
    <position joint="right_shin" kp="800" kv="80" forcerange="-250 250" ctrlrange="-1.6 0.45"/>
    <position joint="right_metatarsus" kp="800" kv="80" forcerange="-250 250" ctrlrange="-0.3 1.6"/>
    <position joint="right_toe_y" kp="600" kv="60" forcerange="-150 150" ctrlrange="-1 1"/>
    <position joint="right_toe_x" kp="600" kv="60" forcerange="-150 150" ctrlrange="-0.5 0.5"/>
    <position joint="right_toe_z" kp="600" kv="60" forcerange="-150 150" ctrlrange="-0.5 0.5"/>
    <position joint="left_thigh_y" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-1 1.6"/>
    <position joint="left_thigh_x" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.4 0.8"/>
    <position joint="left_thigh_z" kp="1000" kv="100" forcerange="-300 300" ctrlrange="-0.3 0.6"/>
    <position joint="left_shin" kp="800" kv="80" forcerange="-250 250" ctrlrange="-1.6 0.45"/>
    <position joint="left_metatarsus" kp="800" kv="80" forcerange="-250 250" ctrlrange="-0.3 1.6"/>
    <position joint="left_toe_y" kp="600" kv="60" forcerange="-150 150" ctrlrange="-1 1"/>
    <position joint="left_toe_x" kp="600" kv="60" forcerange="-150 150" ctrlrange="-0.5 0.5"/>
    <position joint="left_toe_z" kp="600" kv="60" forcerange="-150 150" ctrlrange="-0.5 0.5"/>
  </actuator>
</mujoco>
