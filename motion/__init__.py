"""motion/: mocap and keyframe clips, forward kinematics and operations on motion.

Quaternions are (w, x, y, z). Loading keeps a file's units and axes; conversion is explicit.
"""
from .bvh import load_bvh, parse_bvh, save_bvh
from .clip import UNIT_SCALES, Clip, concatenate, guess_units, guess_up_axis
from .errors import MotionFormatError
from .formats import load, save, save_positions_csv
from .keyframes import LAYOUTS, KeyframeLayout, load_keyframes, save_keyframes
from .npz import load_clip, save_clip
from .skeleton import Skeleton

__all__ = [
    "Clip", "Skeleton", "KeyframeLayout", "MotionFormatError", "UNIT_SCALES", "LAYOUTS",
    "load", "save", "load_bvh", "parse_bvh", "save_bvh", "load_keyframes", "save_keyframes",
    "load_clip", "save_clip", "save_positions_csv", "concatenate", "guess_units", "guess_up_axis",
]
