<!--
  primo's Ant: the Gym Ant-v3 morphology, written anew: a torso sphere (radius 0.25 m) and four
  two-segment legs on the diagonals, z-up, metres, x forward, y left. 9 bodies (torso + 4 x upper,
  lower; Gym's three-body legs fold into two, the hip stub now a torso geom), 8 hinges: each hip
  turns about z (+-30 deg), each ankle about the horizontal axis across its leg (30..70 deg down;
  the axes of the back-left and back-right legs point the other way, so their ranges are
  negated, as in Gym). Sizes and Gym's density (5 kg/m^3, total 0.91 kg) are Gym's.

  qpos0 is Gym's initial pose: torso at 0.75 m, legs straight out (the ankles at 0, outside
  their range; the joint limits fold them on the first steps). The key "stand" is the standing
  pose: ankles at the edge of their range nearest 0 (where a zero control puts their targets)
  and the torso at the height where the foot tips touch the ground.

  Actuators: position actuators, one per hinge, in joint order (Gym lists hip_4 first; we do
  not); gains and torque limits in ant.py. Self-collision is off (contype 2, conaffinity 1).
-->
<mujoco model="ant">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0016666667" integrator="implicitfast"/>
  <default>
    <joint type="hinge" damping="0" armature="0.01" limited="true"/>
    <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" density="5" rgba="0.8 0.6 0.4 1"/>
    <position kp="50" kv="5" forcelimited="true" forcerange="-20 20" ctrllimited="true"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2"/>
    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso" type="sphere" size="0.25"/>
      <geom name="front_left_stub" type="capsule" size="0.08" fromto="0 0 0 0.2 0.2 0"/>
      <geom name="back_left_stub" type="capsule" size="0.08" fromto="0 0 0 -0.2 0.2 0"/>
      <geom name="back_right_stub" type="capsule" size="0.08" fromto="0 0 0 -0.2 -0.2 0"/>
      <geom name="front_right_stub" type="capsule" size="0.08" fromto="0 0 0 0.2 -0.2 0"/>
      <body name="front_left_upper" pos="0.2 0.2 0">
        <joint name="front_left_hip" axis="0 0 1" range="-0.523599 0.523599"/>
        <geom name="front_left_upper" type="capsule" size="0.08" fromto="0 0 0 0.2 0.2 0"/>
        <body name="front_left_lower" pos="0.2 0.2 0">
          <joint name="front_left_ankle" axis="-1 1 0" range="0.523599 1.22173"/>
          <geom name="front_left_lower" type="capsule" size="0.08" fromto="0 0 0 0.4 0.4 0"/>
        </body>
      </body>
      <body name="back_left_upper" pos="-0.2 0.2 0">
        <joint name="back_left_hip" axis="0 0 1" range="-0.523599 0.523599"/>
        <geom name="back_left_upper" type="capsule" size="0.08" fromto="0 0 0 -0.2 0.2 0"/>
        <body name="back_left_lower" pos="-0.2 0.2 0">
          <joint name="back_left_ankle" axis="1 1 0" range="-1.22173 -0.523599"/>
          <geom name="back_left_lower" type="capsule" size="0.08" fromto="0 0 0 -0.4 0.4 0"/>
        </body>
      </body>
      <body name="back_right_upper" pos="-0.2 -0.2 0">
        <joint name="back_right_hip" axis="0 0 1" range="-0.523599 0.523599"/>
        <geom name="back_right_upper" type="capsule" size="0.08" fromto="0 0 0 -0.2 -0.2 0"/>
        <body name="back_right_lower" pos="-0.2 -0.2 0">
          <joint name="back_right_ankle" axis="-1 1 0" range="-1.22173 -0.523599"/>
          <geom name="back_right_lower" type="capsule" size="0.08" fromto="0 0 0 -0.4 -0.4 0"/>
        </body>
      </body>
      <body name="front_right_upper" pos="0.2 -0.2 0">
        <joint name="front_right_hip" axis="0 0 1" range="-0.523599 0.523599"/>
        <geom name="front_right_upper" type="capsule" size="0.08" fromto="0 0 0 0.2 -0.2 0"/>
        <body name="front_right_lower" pos="0.2 -0.2 0">
          <joint name="front_right_ankle" axis="1 1 0" range="0.523599 1.22173"/>
          <geom name="front_right_lower" type="capsule" size="0.08" fromto="0 0 0 0.4 -0.4 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- kp 50, kv 5, torque limit 20 N m (the defaults above); ctrlrange = the joint's range. -->
    <position joint="front_left_hip" ctrlrange="-0.523599 0.523599"/>
    <position joint="front_left_ankle" ctrlrange="0.523599 1.22173"/>
    <position joint="back_left_hip" ctrlrange="-0.523599 0.523599"/>
    <position joint="back_left_ankle" ctrlrange="-1.22173 -0.523599"/>
    <position joint="back_right_hip" ctrlrange="-0.523599 0.523599"/>
    <position joint="back_right_ankle" ctrlrange="-1.22173 -0.523599"/>
    <position joint="front_right_hip" ctrlrange="-0.523599 0.523599"/>
    <position joint="front_right_ankle" ctrlrange="0.523599 1.22173"/>
  </actuator>
  <keyframe>
    <key name="stand" qpos="0 0 0.362843 1 0 0 0  0 0.523599  0 -0.523599  0 -0.523599  0 0.523599"/>
  </keyframe>
</mujoco>
