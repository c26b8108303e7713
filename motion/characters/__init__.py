"""The MuJoCo characters: humanoid, biped, T-Rex, Ant. ``load(name)`` compiles one.

Every character is z-up, metres, x forward; see ``Character`` for what each carries.
"""
from __future__ import annotations

import importlib
from typing import Callable

import mujoco

from .character import Character, Hinge, geom_z_extent, hinges_for_layout
from .character_motion import (CharacterMotion, clip_from_qpos, finite_difference_qvel, motion_from_clip,
                               qpos_from_clip)

NAMES = ("humanoid", "biped", "trex", "ant")


def layout(name: str):
    """Character ``name``'s keyframe layout (a ``KeyframeLayout``), or None (the Ant)."""
    if name not in NAMES:
        raise ValueError(f"unknown character {name!r}; expected one of {', '.join(NAMES)}")
    return getattr(importlib.import_module(f"{__name__}.{name}"), "LAYOUT", None)


def load(name: str, edit: Callable[[mujoco.MjSpec], None] | None = None) -> Character:
    """Compile character ``name`` ("humanoid", "biped", "trex" or "ant"). ``edit`` may change
    the spec before it compiles (an environment adds its sensors and sets the timestep)."""
    if name not in NAMES:
        raise ValueError(f"unknown character {name!r}; expected one of {', '.join(NAMES)}")
    module = importlib.import_module(f"{__name__}.{name}")
    spec = module.spec()
    if edit is not None:
        edit(spec)
    model = spec.compile()
    layout = getattr(module, "LAYOUT", None)
    hinges = hinges_for_layout(model, layout) if layout is not None else {}
    return Character(name=name, model=model, end_effectors=module.END_EFFECTORS, feet=module.FEET,
                     layout=layout, hinges=hinges)


__all__ = ["layout", "Character", "CharacterMotion", "Hinge", "NAMES", "load", "geom_z_extent", "hinges_for_layout",
           "clip_from_qpos", "finite_difference_qvel", "motion_from_clip", "qpos_from_clip"]
