"""Author primo's bundled motion: run ``python data_fixtures/make_fixtures.py`` to rewrite them.

- ``walk_cycle.bvh``: a procedural two-second walk of a 21-joint human skeleton in centimetres,
  y-up, facing +z, 60 fps, in mixed rotation orders (root ZXY with 6 channels, spine YXZ, limbs
  ZXY), with End Sites and a 0-channel toe joint: the shape of a typical mocap export.
- ``humanoid_wave.json``: keyframes of DeepMimic's humanoid (its 44-number layout, metres,
  y-up, facing +x) raising the right arm and waving, with keyframes of varying duration.
- ``humanoid/``: a walking-and-turning corpus for the humanoid, in its keyframe format: a
  straight walk and turns left and right at two rates, from the planted-feet planner in
  ``gait.py`` solved onto the humanoid's own bone lengths (feet neither slide nor sink).
- ``humanoid_long/``: 12 s clips of the same planner (a straight walk, a slow left turn) that no
  training clip is as long as: the held-out test of tracking a clip for 10 s without a fall.
- ``trex/``: the T-Rex's 11 s corpus as in the MCP paper (one forward walk, two left and two
  right turns, at two clearly different rates each way), in its keyframe format at 30 fps: the
  same planner with leg IK on the T-Rex's own legs (``trex_gait.py``, which says how).

Everything is computed from the constants below and in ``trex_gait.py``. Every number written
is rounded to ``DECIMALS`` places, -0 written as 0: numpy's kernels differ between CPUs in the
last bits, which for values near zero (2.2e-16 against 2.1e-16) flipped every printed digit. The
output is the same on every machine within float noise (a test regenerates every file and
compares the numbers with a tolerance, the rest of the text exactly).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))
sys.path.insert(0, str(ROOT))

from gait import Gait, plan, two_link_knee  # noqa: E402
from motion import Clip, Skeleton, save_bvh  # noqa: E402
from motion import characters  # noqa: E402
from motion.formats import round_numbers  # noqa: E402
from motion import quaternion as quat  # noqa: E402
from motion.characters import CharacterMotion, finite_difference_qvel  # noqa: E402
from primo.files import atomic_write_text  # noqa: E402
from retarget.solve import solve_humanoid  # noqa: E402
from trex_gait import TREX_CORPUS, trex_walk  # noqa: E402

#: name -> (speed m/s, turn rate rad/s, seconds)
HUMANOID_CORPUS = {
    "walk": (0.8, 0.0, 4.0),
    "turn_left_slow": (0.8, 0.4, 4.0),
    "turn_left_fast": (0.7, 0.9, 4.0),
    "turn_right_slow": (0.8, -0.4, 4.0),
    "turn_right_fast": (0.7, -0.9, 4.0),
}
HUMANOID_LONG = {
    "walk_12s": (0.8, 0.0, 12.0),
    "turn_left_slow_12s": (0.8, 0.4, 12.0),
}

#: Decimal places of every number written: as fine as the files were before (1/30 s frame times
#: keep their ten digits), far coarser than float noise (1e-16 relative).
DECIMALS = 10

LIMB = ("Zrotation", "Xrotation", "Yrotation")
SPINE = ("Yrotation", "Xrotation", "Zrotation")

# (name, parent, offset cm, channels); left is +x for a y-up character facing +z.
WALKER = [
    ("Hips", None, (0, 92, 0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")),
    ("LeftUpLeg", "Hips", (9, -4, 0), LIMB),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0), LIMB),
    ("LeftFoot", "LeftLeg", (0, -42, 0), LIMB),
    ("LeftToe", "LeftFoot", (0, -4, 12), ()),
    ("RightUpLeg", "Hips", (-9, -4, 0), LIMB),
    ("RightLeg", "RightUpLeg", (0, -42, 0), LIMB),
    ("RightFoot", "RightLeg", (0, -42, 0), LIMB),
    ("RightToe", "RightFoot", (0, -4, 12), ()),
    ("Spine", "Hips", (0, 10, 0), SPINE),
    ("Chest", "Spine", (0, 20, 0), SPINE),
    ("Neck", "Chest", (0, 22, 0), SPINE),
    ("Head", "Neck", (0, 10, 0), SPINE),
    ("LeftShoulder", "Chest", (6, 18, 0), LIMB),
    ("LeftArm", "LeftShoulder", (10, 0, 0), LIMB),
    ("LeftForeArm", "LeftArm", (0, -28, 0), LIMB),
    ("LeftHand", "LeftForeArm", (0, -26, 0), LIMB),
    ("RightShoulder", "Chest", (-6, 18, 0), LIMB),
    ("RightArm", "RightShoulder", (-10, 0, 0), LIMB),
    ("RightForeArm", "RightArm", (0, -28, 0), LIMB),
    ("RightHand", "RightForeArm", (0, -26, 0), LIMB),
]
END_SITES = {"LeftToe": (0, 0, 5), "RightToe": (0, 0, 5), "Head": (0, 18, 0), "LeftHand": (0, -18, 0),
             "RightHand": (0, -18, 0)}


def walk_cycle(fps: int = 60, seconds: float = 2.0, cycle_s: float = 1.0, speed_cm_s: float = 120.0) -> Clip:
    names = [j[0] for j in WALKER]
    parents = [-1 if j[1] is None else names.index(j[1]) for j in WALKER]
    ends = [(names.index(n), off) for n, off in END_SITES.items()]
    sk = Skeleton(names, parents, [j[2] for j in WALKER], [j[3] for j in WALKER],
                  [e[0] for e in ends], [e[1] for e in ends])
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    phase = 2 * np.pi * t / cycle_s
    F, J = len(t), len(names)
    angles = {n: np.zeros((F, 3)) for n in names}  # degrees about x, y, z
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        s = sign * np.sin(phase)
        angles[f"{side}UpLeg"][:, 0] = -25.0 * s                     # hip flexion
        angles[f"{side}Leg"][:, 0] = 5.0 + 35.0 * np.maximum(0.0, np.sin(phase * sign + np.pi / 3))
        angles[f"{side}Foot"][:, 0] = -10.0 * np.cos(phase) * sign
        angles[f"{side}Arm"][:, 0] = 18.0 * s                        # arms swing against the legs
        angles[f"{side}Arm"][:, 2] = -sign * 8.0                     # held slightly away from the body
        angles[f"{side}ForeArm"][:, 0] = -15.0 - 10.0 * np.maximum(0.0, s)
    angles["Spine"][:, 1] = 6.0 * np.sin(phase)
    angles["Chest"][:, 1] = -8.0 * np.sin(phase)
    angles["Head"][:, 0] = 3.0 * np.sin(2 * phase)
    angles["Hips"][:, 2] = 3.0 * np.sin(phase)
    rotations = np.empty((F, J, 4))
    for j, (name, _, _, chans) in enumerate(WALKER):
        order = "".join(c[0] for c in chans if c.endswith("rotation")) or "ZXY"
        a = angles[name][:, ["XYZ".index(ax) for ax in order]]
        rotations[:, j] = quat.from_euler(a, order)
    root = np.stack([np.zeros(F), 92.0 + 1.5 * np.cos(2 * phase), speed_cm_s * t], axis=1)
    return Clip(sk, 1.0 / fps, root, rotations, name="walk_cycle")


def humanoid_wave() -> dict:
    """DeepMimic-layout keyframes: (duration s, right shoulder about x deg, right elbow rad)."""
    keys = [(0.5, 0.0, 0.0), (0.35, -100.0, 0.3), (0.25, -150.0, 1.4), (0.2, -150.0, 0.6),
            (0.2, -150.0, 1.4), (0.3, -150.0, 0.6), (0.5, -100.0, 0.3), (0.5, 0.0, 0.0)]
    frames = []
    for duration, shoulder_deg, elbow in keys:
        shoulder = quat.from_euler(np.array([shoulder_deg]), "X")
        identity = [1.0, 0.0, 0.0, 0.0]
        frame = [duration, 0.0, 0.89, 0.0, *identity,   # root position (y-up) and rotation
                 *identity, *identity,                  # chest, neck
                 *identity, 0.0, *identity,             # right hip, knee, ankle
                 *shoulder.tolist(), elbow,             # right shoulder, elbow (wrist is fixed)
                 *identity, 0.0, *identity,             # left hip, knee, ankle
                 *identity, 0.0]                        # left shoulder, elbow
        frames.append([float(f"{v:.9g}") for v in frame])
    return {"Loop": "none", "Frames": frames}


def _yaw_rotate(yaw: np.ndarray, v) -> np.ndarray:
    """Vectors v (3,) or (F, 3) in a frame yawed by ``yaw`` (F,) expressed in the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.broadcast_to(np.asarray(v, dtype=float), yaw.shape + (3,))
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=-1)


def humanoid_walk(speed: float, turn_rate: float, seconds: float, fps: float = 30.0) -> CharacterMotion:
    """A planted-feet walk on the humanoid: joint positions from the gait plan, placed with the
    humanoid's own bone lengths, solved into hinge angles by the retargeter's solver."""
    human = characters.load("humanoid")
    x = human.forward_kinematics(human.model.qpos0[None])["xpos"][0]
    bone = lambda a, b: float(np.linalg.norm(x[human.body_id(b)] - x[human.body_id(a)]))  # noqa: E731
    thigh, shin = bone("left_hip", "left_knee"), bone("left_knee", "left_ankle")
    g = Gait(speed=speed, turn_rate=turn_rate, hip_width=float(human.model.body_pos[human.body_id("left_hip"), 1]))
    p = plan(g, seconds, fps)
    F = len(p.times)
    pelvis_yaw = p.yaw + 0.06 * np.sin(2 * np.pi * p.times / g.cycle)   # pelvis turns with the stride
    chest_yaw = p.yaw - 0.05 * np.sin(2 * np.pi * p.times / g.cycle)    # shoulders counter-rotate
    pos = {"pelvis": p.pelvis}
    body = lambda name: human.model.body_pos[human.body_id(name)]  # noqa: E731
    pos["chest"] = p.pelvis + _yaw_rotate(pelvis_yaw, body("chest"))
    pos["neck"] = pos["chest"] + _yaw_rotate(chest_yaw, body("neck"))
    pos["head"] = pos["neck"] + np.array([0.0, 0.0, 0.175])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = p.pelvis + _yaw_rotate(pelvis_yaw, body(f"{side}_hip"))
        ankle = p.ankle[side]
        forward = _yaw_rotate(p.foot_yaw[side], [1.0, 0.0, 0.0])
        pos[f"{side}_hip"], pos[f"{side}_ankle"] = hip, ankle
        pos[f"{side}_knee"] = two_link_knee(hip, ankle, forward, thigh, shin)
        pos[f"{side}_toe"] = ankle + 0.12 * forward
        # Arms swing against the leg of their side; elbows stay a little bent.
        swing = -0.35 * sign * np.sin(2 * np.pi * p.times / g.cycle)
        shoulder = pos["chest"] + _yaw_rotate(chest_yaw, body(f"{side}_shoulder"))
        upper = _yaw_rotate(chest_yaw, np.stack([np.sin(swing), np.zeros(F), -np.cos(swing)], axis=-1))
        fore = _yaw_rotate(chest_yaw, np.stack([np.sin(swing + 0.35), np.zeros(F), -np.cos(swing + 0.35)], axis=-1))
        pos[f"{side}_shoulder"] = shoulder
        pos[f"{side}_elbow"] = shoulder + bone(f"{side}_shoulder", f"{side}_elbow") * upper
        pos[f"{side}_wrist"] = pos[f"{side}_elbow"] + bone(f"{side}_elbow", f"{side}_wrist") * fore
    roles = {r: i for i, r in enumerate(pos)}
    qpos, _ = solve_humanoid(human, np.stack(list(pos.values()), axis=1), roles)
    return CharacterMotion("humanoid", qpos, finite_difference_qvel(human.model, qpos, fps), fps, "primo gait planner")


def rounded(path: Path) -> None:
    """Rewrite the motion text file ``path`` with its numbers rounded to ``DECIMALS`` (atomic)."""
    atomic_write_text(path, round_numbers(path.read_text(), DECIMALS))


def main() -> None:
    save_bvh(walk_cycle(), ROOT / "walk_cycle.bvh")
    rounded(ROOT / "walk_cycle.bvh")
    doc = humanoid_wave()
    text = '{\n"Loop": "none",\n"Frames": [\n' + ",\n".join(json.dumps(f) for f in doc["Frames"]) + "\n]\n}\n"
    atomic_write_text(ROOT / "humanoid_wave.json", round_numbers(text, DECIMALS))
    human = characters.load("humanoid")
    for folder, corpus in (("humanoid", HUMANOID_CORPUS), ("humanoid_long", HUMANOID_LONG)):
        (ROOT / folder).mkdir(exist_ok=True)
        for name, (speed, turn, seconds) in corpus.items():
            humanoid_walk(speed, turn, seconds).save(ROOT / folder / f"{name}.json", human)
            rounded(ROOT / folder / f"{name}.json")
    trex = characters.load("trex")
    (ROOT / "trex").mkdir(exist_ok=True)
    for name, (speed, turn, seconds) in TREX_CORPUS.items():
        trex_walk(speed, turn, seconds, trex=trex).save(ROOT / "trex" / f"{name}.json", trex)
        rounded(ROOT / "trex" / f"{name}.json")
    print(f"wrote {ROOT / 'walk_cycle.bvh'}, {ROOT / 'humanoid_wave.json'}, {len(HUMANOID_CORPUS)} clips in "
          f"{ROOT / 'humanoid'}, {len(HUMANOID_LONG)} in {ROOT / 'humanoid_long'} and {len(TREX_CORPUS)} in {ROOT / 'trex'}")


if __name__ == "__main__":
    main()
