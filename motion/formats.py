"""Reading and writing motion by file extension: .bvh, keyframe .json/.txt, primo .npz, .csv."""
from __future__ import annotations

import hashlib
import re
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


# A number in a motion text file (BVH, keyframe JSON): not part of a name such as "Bip01" or "joint_1".
_NUMBER = re.compile(r"(?<![\w.+-])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def round_numbers(text: str, decimals: int) -> str:
    """``text`` with every number rounded to ``decimals`` decimal places and -0 written as 0
    (``%.10g`` of the rounded value: integers stay integers). Output of the same computation on
    CPUs whose floating-point kernels differ in the last bits then reads the same, unless a
    value lies within that noise of a rounding boundary."""
    return _NUMBER.sub(lambda m: f"{round(float(m.group()), decimals) + 0.0:.10g}", text)


def split_numbers(text: str) -> tuple[list[str], np.ndarray]:
    """The text around the numbers (whitespace collapsed) and the numbers, float64 (N,): for
    comparing two motion text files with a tolerance."""
    numbers = np.array([float(m.group()) for m in _NUMBER.finditer(text)], dtype=float)
    return [" ".join(part.split()) for part in _NUMBER.split(text)], numbers


def content_sha256(path: str | Path, decimals: int = 4) -> str:
    """SHA-256 of a motion file's content rather than its bytes: text files (BVH, keyframes,
    CSV) with every number rounded to ``decimals`` places and whitespace collapsed; ``.npz``
    files by their arrays' names, shapes and values (floats rounded the same way). A file
    regenerated on another CPU, which differs from the original by float noise, keeps its
    hash; any change of 10**-decimals or more in a value (or of a name) changes it."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as z:
            for name in sorted(z.files):
                a = z[name]
                if a.dtype.kind == "f":
                    a = np.round(a.astype(np.float64), decimals) + 0.0
                digest.update(f"{name} {a.dtype.str} {a.shape}\n".encode())
                digest.update(np.ascontiguousarray(a).tobytes())
    else:
        text = round_numbers(path.read_text(encoding="utf-8-sig"), decimals)
        digest.update(" ".join(text.split()).encode())
    return digest.hexdigest()
