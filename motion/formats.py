"""Reading and writing motion by file extension: .bvh, keyframe .json/.txt, primo .npz, .csv."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.files import atomic_open

from .bvh import load_bvh, save_bvh
from .clip import Clip
from .keyframes import KeyframeLayout, load_keyframes, save_keyframes
from .npz import load_clip, save_clip

READ_SUFFIXES = {".bvh": "bvh", ".json": "keyframes", ".txt": "keyframes", ".npz": "npz"}
WRITE_SUFFIXES = {".bvh": "bvh", ".json": "keyframes", ".txt": "keyframes", ".npz": "npz", ".csv": "csv"}


def format_of(path: str | Path, writing: bool = False) -> str:
    suffixes = WRITE_SUFFIXES if writing else READ_SUFFIXES
    kind = suffixes.get(Path(path).suffix.lower())
    if kind is None:
        raise ValueError(f"{path}: unknown motion file type {Path(path).suffix or '(none)'!r}; "
                         f"expected {', '.join(suffixes)}")
    return kind


def load(path: str | Path, layout: str | KeyframeLayout = "humanoid", fps: float | None = None) -> Clip:
    """Load any supported motion file as a Clip in the file's own units and axes."""
    kind = format_of(path)
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if kind == "bvh":
        clip = load_bvh(path)
    elif kind == "npz":
        clip = load_clip(path)
    else:
        return load_keyframes(path, layout, fps)
    return clip.resample(fps) if fps else clip


def save(clip: Clip, path: str | Path, layout: str | KeyframeLayout = "humanoid") -> None:
    """Write a Clip by the extension of ``path`` (atomically)."""
    kind = format_of(path, writing=True)
    if kind == "bvh":
        save_bvh(clip, path)
    elif kind == "npz":
        save_clip(clip, path)
    elif kind == "keyframes":
        save_keyframes(clip, path, layout)
    else:
        save_positions_csv(clip, path)


def save_positions_csv(clip: Clip, path: str | Path) -> None:
    """World joint positions per frame: ``frame,time,<joint>.x,<joint>.y,<joint>.z,...``,
    in the clip's units and axes."""
    pos = clip.global_positions().reshape(clip.num_frames, -1)
    header = ["frame", "time"] + [f"{n}.{a}" for n in clip.joint_names for a in "xyz"]
    frames = np.arange(clip.num_frames)
    table = np.column_stack([frames, frames * clip.frame_time, pos]) if clip.num_frames else np.zeros((0, len(header)))
    with atomic_open(path, "w") as f:
        f.write(",".join(header) + "\n")
        np.savetxt(f, table, delimiter=",", fmt=["%d"] + ["%.9g"] * (len(header) - 1))
