"""The T-Rex's walking-and-turning corpus: the planted-feet planner (``gait.py``) on its legs.

The paper (Peng et al. 2019, MCP) trains its T-Rex on 11 s of artist keyframes: one forward
walk, two left turns and two right turns. ``TREX_CORPUS`` is that corpus, authored here: a 3 s
walk and 2 s turns each way at two clearly different rates. ``make_fixtures.py`` writes it as
T-Rex keyframe clips (``trex/*.json``, 30 fps).

How a frame is posed (world frame, z-up, metres):

- The planner's "ankle" is the T-Rex's toe joint (the toe body's origin, ``foot_height`` = its
  rest height above the sole), shifted ``TOE_AHEAD`` forward along the foot so that at
  mid-stance the ankle sits under the hip; during stance it is fixed on the ground.
- The root follows the planner's pelvis (its height and bob chosen so both legs reach), yawed
  with the path plus a small stride-synchronous wobble; the body stays level.
- Each leg lies in a plane through its hip and toe joint that contains the foot's forward
  direction; the knee and ankle hinges are perpendicular to it, so their single hinges make
  the bends exactly. The metatarsus keeps its rest inclination in that plane (ankle joint =
  toe joint + the rest metatarsus vector); femur and tibia are solved by ``two_link_knee``,
  the knee bending forward as at rest. The toe box stays flat, turned with the foot's yaw.
- The torso cancels the pelvis wobble; the neck pitches against the bob so the head moves
  less, and the head stays level; the tail swings a few degrees against the stride; the arms
  are still.

Every body's world rotation aligns its rest bone with the new one (twist fixed by the leg
plane's normal); local rotations are taken against the parent's actual frame and turned into
hinge angles with ``hinge_angles``; every angle is checked against the model's ``jnt_range``.
"""
from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from gait import Gait, plan, two_link_knee
from motion import characters
from motion.characters import Character, CharacterMotion, finite_difference_qvel
from motion.characters.character_motion import hinge_angles

FPS = 30.0
#: name -> (speed m/s, turn rate rad/s, seconds); 3 + 4 x 2 = 11 s.
TREX_CORPUS = {
    "walk": (0.7, 0.0, 3.0),
    "turn_left_slow": (0.6, 0.35, 2.0),
    "turn_left_fast": (0.6, 0.8, 2.0),
    "turn_right_slow": (0.6, -0.35, 2.0),
    "turn_right_fast": (0.6, -0.8, 2.0),
}
# A 0.8 s cycle is 24 frames at 30 fps; a stance of 14 of them puts lift-off and touch-down on
# frames, so no frame catches a foot a few millimetres off the ground while it starts to move.
CYCLE = 0.8
STANCE = 14.0 / 24.0
STEP_HEIGHT = 0.07
PELVIS_HEIGHT = 1.0    # m, mean root height: 1.02 at rest; legs at most 96 % of their reach (97 % at rest)
BOB = 0.012
TOE_AHEAD = 0.06       # m, toe joint ahead of the planner's foot point: the ankle under the hip at mid-stance
PELVIS_WOBBLE = 0.04   # rad, yaw with the stride
TAIL_SWING = 0.035     # rad per tail segment, against the stride
NECK_LEVER = 0.22      # m, neck1 to the head's centre, horizontally: the neck pitch that offsets the bob


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(primary: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """(..., 3, 3) columns: primary, lateral (made orthogonal), primary x lateral."""
    e1 = _unit(primary)
    e2 = _unit(lateral - np.sum(lateral * e1, axis=-1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def _align(bone: np.ndarray, lateral: np.ndarray, rest_bone: np.ndarray) -> np.ndarray:
    """World rotations (F, 3, 3) taking the rest bone (in the unrotated rest frame, lateral +y)
    onto ``bone`` (F, 3) with +y onto ``lateral`` (F, 3)."""
    rest = _frame(rest_bone, np.array([0.0, 1.0, 0.0]))
    return _frame(bone, lateral) @ rest.T


def _yaw(angle: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(angle), np.sin(angle), np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], axis=-2)


def _quat(m: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(m).as_quat(scalar_first=True)


def trex_walk(speed: float, turn_rate: float, seconds: float, fps: float = FPS,
              trex: Character | None = None) -> CharacterMotion:
    """A planted-feet walk of the T-Rex along an arc of ``turn_rate`` rad/s (+ left)."""
    trex = trex or characters.load("trex")
    m = trex.model
    pos = lambda name: m.body_pos[trex.body_id(name)].copy()  # noqa: E731
    femur, tibia, meta = pos("left_shin"), pos("left_metatarsus"), pos("left_toe")
    foot_height = float(sum(pos(b)[2] for b in ("root", "left_thigh", "left_shin", "left_metatarsus", "left_toe")))
    g = Gait(speed=speed, turn_rate=turn_rate, cycle=CYCLE, stance=STANCE, step_height=STEP_HEIGHT,
             pelvis_height=PELVIS_HEIGHT, bob=BOB, hip_width=float(pos("left_thigh")[1]), foot_height=foot_height)
    p = plan(g, seconds, fps)
    F = len(p.times)
    phase = 2 * np.pi * p.times / g.cycle
    pelvis = _yaw(p.yaw + PELVIS_WOBBLE * np.sin(phase))
    world = {"root": pelvis}
    local: dict[str, np.ndarray] = {}
    for side in ("left", "right"):
        hip = p.pelvis + pelvis @ pos(f"{side}_thigh")
        forward = np.stack([np.cos(p.foot_yaw[side]), np.sin(p.foot_yaw[side]), np.zeros(F)], axis=-1)
        toe = p.ankle[side] + TOE_AHEAD * forward
        lateral = _unit(np.cross(forward, toe - hip))        # the leg plane's normal, +y at rest
        up = np.cross(forward, lateral)
        ankle = toe - meta[0] * forward - meta[2] * up       # the metatarsus at its rest inclination
        knee = two_link_knee(hip, ankle, forward, float(np.linalg.norm(femur)), float(np.linalg.norm(tibia)))
        world[f"{side}_thigh"] = _align(knee - hip, lateral, femur)
        world[f"{side}_shin"] = _align(ankle - knee, lateral, tibia)
        world[f"{side}_metatarsus"] = _align(toe - ankle, lateral, meta)
        world[f"{side}_toe"] = _yaw(p.foot_yaw[side])       # flat on the ground, turned with the foot
        for body, parent in (("thigh", "root"), ("shin", "thigh"), ("metatarsus", "shin"), ("toe", "metatarsus")):
            local[f"{side}_{body}"] = np.swapaxes(world[parent if parent == "root" else f"{side}_{parent}"], -1, -2) \
                @ world[f"{side}_{body}"]
    # Upper body and tail: small rotations about the hinge axes themselves.
    angles: dict[str, np.ndarray] = {}
    angles["torso_z"] = -PELVIS_WOBBLE * np.sin(phase)
    neck = -(p.pelvis[:, 2] - g.pelvis_height) / NECK_LEVER
    angles["neck1_y"], angles["head_y"] = neck, -neck
    for i in range(1, 6):
        angles[f"tail{i}_z"] = -TAIL_SWING * np.sin(phase - 0.35 * i)
    qpos = np.tile(m.qpos0, (F, 1))
    adr = m.jnt_qposadr[m.body_jntadr[trex.body_id("root")]]
    qpos[:, adr:adr + 3] = p.pelvis
    qpos[:, adr + 3:adr + 7] = _quat(pelvis)
    for name, rot in local.items():
        hinges = trex.hinges[name]
        q = _quat(rot)
        if len(hinges) == 1:
            # The leg plane holds the bend: the rotation must be about the hinge axis alone.
            off = np.abs(np.cross(q[:, 1:], hinges[0].axis)).max()
            if off > 1e-9:
                raise AssertionError(f"{name}: bend leaves its hinge's plane by {off:.2g}")
        a = np.unwrap(hinge_angles(q, np.array([h.axis for h in hinges])), axis=0)
        for h, col in zip(hinges, a.T):
            qpos[:, h.qpos] = col
    for name, a in angles.items():
        qpos[:, m.jnt_qposadr[m.joint(name).id]] = a
    for j in range(m.njnt):
        lo, hi = m.jnt_range[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and lo < hi:
            v = qpos[:, m.jnt_qposadr[j]]
            if v.min() < lo or v.max() > hi:
                raise ValueError(f"{m.joint(j).name} reaches {v.min():.3f}..{v.max():.3f}, outside {lo}..{hi}")
    return CharacterMotion("trex", qpos, finite_difference_qvel(m, qpos, fps), fps, "primo gait planner")


def corpus(fps: float = FPS) -> dict[str, CharacterMotion]:
    trex = characters.load("trex")
    return {name: trex_walk(speed, turn, seconds, fps, trex) for name, (speed, turn, seconds) in TREX_CORPUS.items()}
