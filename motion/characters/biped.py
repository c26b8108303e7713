"""The biped: the humanoid without head and arms, built from it with MjSpec.

The removed subtrees (neck; both shoulders with elbows and wrists) weigh 8 kg; the paper's
biped weighs 42 kg, so the 5 kg it has beyond the humanoid's remaining 37 kg go to the chest
(mass where the arms' and head's would sit), its inertia scaled with it.
"""
from __future__ import annotations

import mujoco

from ..keyframes import HUMANOID, KeyframeLayout
from . import humanoid

REMOVED = ("neck", "right_shoulder", "left_shoulder")
TARGET_MASS = 42.0


def _kept_joints() -> list[int]:
    """Indices of the humanoid's keyframe joints outside the removed subtrees."""
    removed: set[int] = set()
    for i, (name, parent) in enumerate(zip(HUMANOID.joint_names, HUMANOID.parents)):
        if name in REMOVED or parent in removed:
            removed.add(i)
    return [i for i in range(len(HUMANOID.joint_names)) if i not in removed]


_KEPT = _kept_joints()
LAYOUT = KeyframeLayout(
    name="biped",
    joint_names=tuple(HUMANOID.joint_names[i] for i in _KEPT),
    parents=tuple(-1 if HUMANOID.parents[i] < 0 else _KEPT.index(HUMANOID.parents[i]) for i in _KEPT),
    kinds=tuple(HUMANOID.kinds[i] for i in _KEPT),
    offsets=tuple(HUMANOID.offsets[i] for i in _KEPT),
)
END_EFFECTORS = ("right_ankle", "left_ankle")
FEET = humanoid.FEET


def spec() -> mujoco.MjSpec:
    s = humanoid.spec()
    s.modelname = "biped"
    for name in REMOVED:
        s.delete(s.body(name))
    # Actuators of deleted joints go with them; chest takes the mass that makes the table's 42 kg.
    missing = TARGET_MASS - float(s.compile().body_mass[1:].sum())
    s.geom("chest").mass += missing
    return s
