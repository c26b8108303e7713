"""The humanoid: DeepMimic's humanoid3d, whose keyframe clips play on it directly."""
from __future__ import annotations

from pathlib import Path

import mujoco

from ..keyframes import HUMANOID

XML = Path(__file__).with_name("humanoid.xml")
LAYOUT = HUMANOID
END_EFFECTORS = ("right_ankle", "left_ankle", "right_wrist", "left_wrist", "neck")
FEET = ("right_ankle", "left_ankle")


def spec() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(XML))
