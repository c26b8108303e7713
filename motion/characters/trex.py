"""The T-Rex: a 20-body theropod matching the MCP paper's Table 3 (Peng et al. 2019).

Table 3 gives only totals, and they hold on the compiled model: 20 bodies, 54.5 kg, 1.66 m
standing height (top of the head to the soles of the toes, at the rest pose), 55 DoF (a free
root and 49 hinges), 49 actuators (one position actuator per hinge), and a state of
1 + 13 x 20 = 261 numbers. The rest is our own design, in ``trex.xml``:

    body         hinges  mass kg  what it is
    root         free    10       pelvis; the hip joints and the tail hang from it
    torso        3       12       chest, rising forward from the pelvis
    neck1/neck2  3, 3    2, 1.5   an S-raised neck: the head's top is the 1.66 m
    head         3       3
    right/left_arm  3    0.3      vestigial forelimbs
    tail1..tail5 3 each  3, 2, 1.2, 0.7, 0.3   a tapering counterweight, 1 m long
    right/left_thigh 3   5        hip (spherical)
    right/left_shin  1   2.5      knee, flexes with a negative angle (as the humanoid's)
    right/left_metatarsus 1  1    ankle (intertarsal), flexes with a positive angle
    right/left_toe   3   0.6      the toe joint acts as the humanoid's ankle: the foot box
                                  (24 x 11 cm) is the only part meant to touch the ground

9 spherical joints in the axial chain (27) + 2 arms (6) + 2 legs x (3 + 1 + 1 + 3) (16) = 49.
Mass is heaviest at the pelvis, torso and thighs and falls off along the tail; the centre of
mass sits 0.107 m ahead of the pelvis centre (0.077 m ahead of the hip joints), above the toe
joints (0.11 m) and the ankles (0.08 m), so the standing pose needs small joint torques.
Ranges are plausible for a bird-like animal (knee -1.6..0.45, ankle -0.3..1.6, hip flexion
-1..1.6, neck +-0.8, tail pitch +-0.5, yaw +-0.6, twist +-0.3); roll and yaw ranges of right
and left limbs mirror each other. As on the humanoid (and in DeepMimic), only the revolute
knees and ankles are hard-limited; the ranges of the spherical joints bound their PD targets
(ctrlrange) and the retargeter.

PD gains (kp in N m/rad, kv = kp / 10 in N m s/rad as in DeepMimic's humanoid, torque limit
in N m). The upper body and tail are sized by the worst-case gravity torque ``tau_g`` of the
subtree a joint moves (subtree weight times the distance to its centre of mass): kp ~ 15-45
tau_g, so gravity sags a joint by at most ~3.5 degrees, and the limit ~ 4-11 tau_g, leaving
room to accelerate. The lightest links (tail tip, arms) get a floor, kp 20-30, so they are
not limp: their natural frequency sqrt(kp / I) is 40-50 rad/s, as the heavier links' 17-45:

    torso 1000 / 300 (tau_g 60)   neck1 300 / 80 (19)   neck2 200 / 50 (9)   head 100 / 30 (3.3)
    tail1 500 / 150 (24)   tail2 300 / 80 (11)   tail3 150 / 40 (4.4)   tail4 60 / 15 (1.3)
    tail5 20 / 5 (0.24)    arms 30 / 10 (0.23)

The legs are sized by stance, not by their own weight: a standing digitigrade leg is four
compliant joints in series under the whole body, an inverted pendulum that buckles forward
unless the joints are stiff enough. Linearising the standing model (``mjd_transitionFD``) puts
the threshold at about kp = 475 on all leg joints (a first try at 600 / 600 / 500 / 400 for
hip / knee / ankle / toe slowly pitched onto its face); the chosen gains keep it stable
down to 0.7 times their value, so the character stands with its targets at zero (and rides
out a 0.2 m/s shove forward, 0.3 m/s back or sideways):

    thigh (hip) 1000 / 300   shin (knee) 800 / 250   metatarsus (ankle) 800 / 250   toe 600 / 150

The torque limits hold a single-leg stance with the centre of pressure at the tip of the foot
(~65 N m at the toe joint) with margin, and running-like ground forces (~2.5 body weights,
~150 N m at the hip); they are 1.5-1.7 times the humanoid's at the matching joints (hip 200,
knee 150, ankle 90 N m), for 1.2 times its mass carried on bent legs.

Keyframe format (``LAYOUT``, DeepMimic-style, y-up): the joints in body order, each body a
joint (spherical, revolute or fixed by its hinge count), offsets = the body positions turned
into the y-up frame, MuJoCo (x, y, z) -> (x, z, -y); the root's offset is zero, as the
humanoid's: frames carry the root position.
"""
from __future__ import annotations

from pathlib import Path

import mujoco

from ..keyframes import KeyframeLayout

XML = Path(__file__).with_name("trex.xml")
END_EFFECTORS = ("right_toe", "left_toe", "head", "tail5")
FEET = ("right_toe", "left_toe")
_KIND_BY_HINGES = {3: "spherical", 1: "revolute", 0: "fixed"}


def spec() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(XML))


def _layout() -> KeyframeLayout:
    """The keyframe layout read off ``trex.xml``: one joint per body, in body order."""
    s = spec()  # kept alive while its bodies are read
    bodies = list(s.bodies)[1:]  # [0] is the world
    index = {b.name: i for i, b in enumerate(bodies)}
    names, parents, kinds, offsets = [], [], [], []
    for b in bodies:
        joints = list(b.joints)
        if b.name == "root":
            kind, offset = "root", (0.0, 0.0, 0.0)
        else:
            if len(joints) not in _KIND_BY_HINGES or any(j.type != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
                raise ValueError(f"trex.xml: body {b.name!r} has joints no keyframe joint kind matches")
            kind = _KIND_BY_HINGES[len(joints)]
            x, y, z = (float(v) for v in b.pos)
            offset = (x, z, 0.0 - y)
        names.append(b.name)
        parents.append(index.get(b.parent.name, -1))
        kinds.append(kind)
        offsets.append(offset)
    return KeyframeLayout(name="trex", joint_names=tuple(names), parents=tuple(parents),
                          kinds=tuple(kinds), offsets=tuple(offsets))


LAYOUT = _layout()
