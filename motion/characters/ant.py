"""The Ant: Gym's Ant-v3 morphology, written for primo (``ant.xml``), with PD position actuators.

Morphology as Gym's: a torso sphere of radius 0.25 m and four legs on the diagonals, each a
hip stub (0.28 m, part of the torso body here), an upper segment (0.28 m) turning about z at
the hip (+-30 deg) and a lower segment (0.57 m) turning at the ankle about the horizontal axis
across the leg (30..70 deg downward; two legs' axes point the other way, so their ranges are
-70..-30 deg, as in Gym). Capsule radius 0.08 m; Gym's density of 5 kg/m^3 gives 0.91 kg.
9 bodies (torso, then per leg ``<leg>_upper`` and ``<leg>_lower``; legs front_left,
back_left, back_right, front_right, counterclockwise from above, Gym's order), nq 15,
nv 14, 8 actuators in joint order.

``qpos0`` is Gym's initial pose (torso at 0.75 m, legs straight out, ankles outside their
range). The model key ``"stand"`` (``model.key("stand")``) stands the ant on its four foot
tips with the ankles at 30 deg: where a zero control puts the ankle targets (ctrl is clamped
to ctrlrange), so a zero control holds it there.

Actuators: position, not Gym's motors (gear 150, ctrl in [-1, 1]), so the policy acts like
the other characters' (targets in joint angles, ctrlrange = the joint's range). kp = 50
N m/rad, kv = kp / 10 = 5 N m s/rad (DeepMimic's ratio). Standing on four feet each ankle
carries ~1.1 N m (a quarter of the weight, 2.2 N, at 0.49 m), ~2.2 N m on the two feet of a
trot; kp 50 keeps that to a few hundredths of a radian. The torque limit, 20 N m, is about 9
times the trot load, so legs lift and push briskly, and about what the PD asks for at a
0.4 rad error (the ankle's full range is 0.7 rad): an open-loop trot (2 Hz, hips +-0.4 rad,
ankles 30..53 deg) walks at ~0.4 m/s with it. It is well under Gym's 150 N m, which lets
Gym's ant throw itself over. Joints have the other characters' armature (0.01) and no passive
damping, not Gym's armature 1 and damping 1, which steady its 0.01 s step; ours is 1/600 s.
"""
from __future__ import annotations

from pathlib import Path

import mujoco

XML = Path(__file__).with_name("ant.xml")
LEGS = ("front_left", "back_left", "back_right", "front_right")
FEET = tuple(f"{leg}_lower" for leg in LEGS)
END_EFFECTORS = FEET
LAYOUT = None  # no keyframe format: the ant imitates no clips


def spec() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(XML))
