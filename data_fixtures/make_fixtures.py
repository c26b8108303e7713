"""Author primo's bundled motion: run ``python data_fixtures/make_fixtures.py`` to rewrite them.

- ``walk_cycle.bvh``: a procedural two-second walk of a 21-joint human skeleton in centimetres,
  y-up, facing +z, 60 fps, in mixed rotation orders (root ZXY with 6 channels, spine YXZ, limbs
  ZXY), with End Sites and a 0-channel toe joint: the shape of a typical mocap export.
- ``humanoid_wave.json``: keyframes of DeepMimic's humanoid (its 44-number layout, metres,
  y-up, facing +x) raising the right arm and waving, with keyframes of varying duration.

Everything is computed from the constants below; the output is byte-for-byte reproducible
(a test regenerates both files and compares).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from motion import Clip, Skeleton, save_bvh  # noqa: E402
from motion import quaternion as quat  # noqa: E402
from primo.files import atomic_write_text  # noqa: E402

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


def main() -> None:
    save_bvh(walk_cycle(), ROOT / "walk_cycle.bvh")
    doc = humanoid_wave()
    text = '{\n"Loop": "none",\n"Frames": [\n' + ",\n".join(json.dumps(f) for f in doc["Frames"]) + "\n]\n}\n"
    atomic_write_text(ROOT / "humanoid_wave.json", text)
    print(f"wrote {ROOT / 'walk_cycle.bvh'} and {ROOT / 'humanoid_wave.json'}")


if __name__ == "__main__":
    main()
