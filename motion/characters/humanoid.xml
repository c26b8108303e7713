<!--
  primo's humanoid: DeepMimic's humanoid3d (15 bodies, 45 kg) in MuJoCo, z-up, metres, x forward,
  y left. Offsets, masses, shapes, joint limits, torque limits and PD gains are DeepMimic's
  (data/characters/humanoid3d.txt and data/controllers/humanoid3d_ctrl.txt), turned from its
  y-up frame (x forward, z right) by +90 deg about x: DeepMimic (x, y, z) is MuJoCo (x, -z, y).
  Each spherical joint is three hinges (J_y about -y, i.e. DeepMimic's z; J_x; J_z, DeepMimic's
  y), each driven by a position actuator so PD control runs inside MuJoCo's substeps. Knees and
  elbows are one hinge about -y (DeepMimic's z), so their angles keep DeepMimic's sign. Wrists
  are fixed. As in DeepMimic, only knees and elbows have hard joint limits; a spherical joint's
  ranges bound its PD targets (ctrlrange) and the retargeter, not the physics: DeepMimic's own
  clips leave them (its run by 0.52 rad at the shoulders). Self-collision is off (contype 2, conaffinity 1 collides only with the ground).
-->
<mujoco model="humanoid">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0016666667" integrator="implicitfast"/>
  <default>
    <joint type="hinge" damping="0" armature="0.01" limited="false"/>
    <geom contype="2" conaffinity="1" condim="3" friction="0.9 0.005 0.0001" rgba="0.47 0.55 0.69 1"/>
    <position forcelimited="true" ctrllimited="true"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2"/>
    <body name="root" pos="0 0 0.881416">
      <freejoint name="root"/>
      <geom name="root" type="sphere" size="0.09" pos="0 0 0.07" mass="6"/>
      <body name="chest" pos="0 0 0.236151">
        <joint name="chest_y" axis="0 -1 0" range="-1.2 1.2"/>
        <joint name="chest_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="chest_z" axis="0 0 1" range="-1.2 1.2"/>
        <geom name="chest" type="sphere" size="0.11" pos="0 0 0.12" mass="14"/>
        <body name="neck" pos="0 0 0.223894">
          <joint name="neck_y" axis="0 -1 0" range="-1 1"/>
          <joint name="neck_x" axis="1 0 0" range="-1 1"/>
          <joint name="neck_z" axis="0 0 1" range="-1 1"/>
          <geom name="neck" type="sphere" size="0.1025" pos="0 0 0.175" mass="2"/>
        </body>
        <body name="right_shoulder" pos="-0.02405 -0.18311 0.2435">
          <joint name="right_shoulder_y" axis="0 -1 0" range="-0.7 3.14"/>
          <joint name="right_shoulder_x" axis="1 0 0" range="-3.14 0.5"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-1.5 1.5"/>
          <geom name="right_shoulder" type="capsule" size="0.045" fromto="0 0 -0.05 0 0 -0.23" mass="1.5"/>
          <body name="right_elbow" pos="0 0 -0.274788">
            <joint name="right_elbow" limited="true" axis="0 -1 0" range="0 3.14"/>
            <geom name="right_elbow" type="capsule" size="0.04" fromto="0 0 -0.0525 0 0 -0.1875" mass="1"/>
            <body name="right_wrist" pos="0 0 -0.258947">
              <geom name="right_wrist" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>
        <body name="left_shoulder" pos="-0.02405 0.18311 0.2435">
          <joint name="left_shoulder_y" axis="0 -1 0" range="-0.7 3.14"/>
          <joint name="left_shoulder_x" axis="1 0 0" range="-0.5 3.14"/>
          <joint name="left_shoulder_z" axis="0 0 1" range="-1.5 1.5"/>
          <geom name="left_shoulder" type="capsule" size="0.045" fromto="0 0 -0.05 0 0 -0.23" mass="1.5"/>
          <body name="left_elbow" pos="0 0 -0.274788">
            <joint name="left_elbow" limited="true" axis="0 -1 0" range="0 3.14"/>
            <geom name="left_elbow" type="capsule" size="0.04" fromto="0 0 -0.0525 0 0 -0.1875" mass="1"/>
            <body name="left_wrist" pos="0 0 -0.258947">
              <geom name="left_wrist" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip" pos="0 -0.084887 0">
        <joint name="right_hip_y" axis="0 -1 0" range="-1.57 2.57"/>
        <joint name="right_hip_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="right_hip_z" axis="0 0 1" range="-1 1"/>
        <geom name="right_hip" type="capsule" size="0.055" fromto="0 0 -0.06 0 0 -0.36" mass="4.5"/>
        <body name="right_knee" pos="0 0 -0.421546">
          <joint name="right_knee" limited="true" axis="0 -1 0" range="-3.14 0"/>
          <geom name="right_knee" type="capsule" size="0.05" fromto="0 0 -0.045 0 0 -0.355" mass="3"/>
          <body name="right_ankle" pos="0 0 -0.40987">
            <joint name="right_ankle_y" axis="0 -1 0" range="-1.57 1.57"/>
            <joint name="right_ankle_x" axis="1 0 0" range="-1 1"/>
            <joint name="right_ankle_z" axis="0 0 1" range="-1 1"/>
            <geom name="right_ankle" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
          </body>
        </body>
      </body>
      <body name="left_hip" pos="0 0.084887 0">
        <joint name="left_hip_y" axis="0 -1 0" range="-1.57 2.57"/>
        <joint name="left_hip_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="left_hip_z" axis="0 0 1" range="-1 1"/>
        <geom name="left_hip" type="capsule" size="0.055" fromto="0 0 -0.06 0 0 -0.36" mass="4.5"/>
        <body name="left_knee" pos="0 0 -0.421546">
          <joint name="left_knee" limited="true" axis="0 -1 0" range="-3.14 0"/>
          <geom name="left_knee" type="capsule" size="0.05" fromto="0 0 -0.045 0 0 -0.355" mass="3"/>
          <body name="left_ankle" pos="0 0 -0.40987">
            <joint name="left_ankle_y" axis="0 -1 0" range="-1.57 1.57"/>
            <joint name="left_ankle_x" axis="1 0 0" range="-1 1"/>
            <joint name="left_ankle_z" axis="0 0 1" range="-1 1"/>
            <geom name="left_ankle" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- kp, kv (= DeepMimic's kd) and torque limits per joint; ctrlrange = the joint's range. -->
    <position joint="chest_y" kp="1000" kv="100" forcerange="-200 200" ctrlrange="-1.2 1.2"/>
    <position joint="chest_x" kp="1000" kv="100" forcerange="-200 200" ctrlrange="-1.2 1.2"/>
    <position joint="chest_z" kp="1000" kv="100" forcerange="-200 200" ctrlrange="-1.2 1.2"/>
    <position joint="neck_y" kp="100" kv="10" forcerange="-50 50" ctrlrange="-1 1"/>
    <position joint="neck_x" kp="100" kv="10" forcerange="-50 50" ctrlrange="-1 1"/>
    <position joint="neck_z" kp="100" kv="10" forcerange="-50 50" ctrlrange="-1 1"/>
    <position joint="right_hip_y" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1.57 2.57"/>
    <position joint="right_hip_x" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1.2 1.2"/>
    <position joint="right_hip_z" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1 1"/>
    <position joint="right_knee" kp="500" kv="50" forcerange="-150 150" ctrlrange="-3.14 0"/>
    <position joint="right_ankle_y" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1.57 1.57"/>
    <position joint="right_ankle_x" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1 1"/>
    <position joint="right_ankle_z" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1 1"/>
    <position joint="right_shoulder_y" kp="400" kv="40" forcerange="-100 100" ctrlrange="-0.7 3.14"/>
    <position joint="right_shoulder_x" kp="400" kv="40" forcerange="-100 100" ctrlrange="-3.14 0.5"/>
    <position joint="right_shoulder_z" kp="400" kv="40" forcerange="-100 100" ctrlrange="-1.5 1.5"/>
    <position joint="right_elbow" kp="300" kv="30" forcerange="-60 60" ctrlrange="0 3.14"/>
    <position joint="left_hip_y" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1.57 2.57"/>
    <position joint="left_hip_x" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1.2 1.2"/>
    <position joint="left_hip_z" kp="500" kv="50" forcerange="-200 200" ctrlrange="-1 1"/>
    <position joint="left_knee" kp="500" kv="50" forcerange="-150 150" ctrlrange="-3.14 0"/>
    <position joint="left_ankle_y" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1.57 1.57"/>
    <position joint="left_ankle_x" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1 1"/>
    <position joint="left_ankle_z" kp="400" kv="40" forcerange="-90 90" ctrlrange="-1 1"/>
    <position joint="left_shoulder_y" kp="400" kv="40" forcerange="-100 100" ctrlrange="-0.7 3.14"/>
    <position joint="left_shoulder_x" kp="400" kv="40" forcerange="-100 100" ctrlrange="-0.5 3.14"/>
    <position joint="left_shoulder_z" kp="400" kv="40" forcerange="-100 100" ctrlrange="-1.5 1.5"/>
    <position joint="left_elbow" kp="300" kv="30" forcerange="-60 60" ctrlrange="0 3.14"/>
  </actuator>
</mujoco>
