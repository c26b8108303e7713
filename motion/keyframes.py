"""Keyframe clips in DeepMimic's JSON format.

A file is ``{"Loop": "wrap" | "none", "Frames": [[duration, root position (3), root rotation
w, x, y, z (4), then per joint a quaternion (4, spherical), an angle (1, revolute) or nothing
(fixed)], ...]}``. ``duration`` is the time from a frame to the next (the last one's is not
used). A ``KeyframeLayout`` says which joints a frame lists and how.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from primo.files import atomic_write_text

from . import quaternion as quat
from .clip import Clip, interpolate
from .errors import MotionFormatError
from .skeleton import Skeleton

#: Rate at which keyframes of varying duration are sampled when no fps is asked for.
DEFAULT_FPS = 30.0
_KIND_SIZE = {"root": 7, "spherical": 4, "revolute": 1, "fixed": 0}
_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
_KIND_CHANNELS = {"spherical": ("Zrotation", "Yrotation", "Xrotation"), "revolute": ("Zrotation",), "fixed": ()}


@dataclass(frozen=True)
class KeyframeLayout:
    """The joints of one character's keyframe format.

    joint_names, parents, kinds ("root" first, then "spherical" | "revolute" | "fixed"):
    in frame order. offsets: (J, 3) metres, the character's rest frame (DeepMimic: y-up).
    Revolute joints turn about their local z axis, as in DeepMimic.
    """

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    kinds: tuple[str, ...]
    offsets: tuple[tuple[float, float, float], ...]
    up: str = "y"

    @property
    def frame_size(self) -> int:
        return 1 + sum(_KIND_SIZE[k] for k in self.kinds)

    def skeleton(self) -> Skeleton:
        channels = [_ROOT_CHANNELS if k == "root" else _KIND_CHANNELS[k] for k in self.kinds]
        return Skeleton(self.joint_names, np.array(self.parents), np.array(self.offsets), channels)


# DeepMimic's humanoid (data/characters/humanoid3d.txt): 15 joints, 44 numbers a frame, y-up.
_RIGHT_LEG = (("right_hip", 0, "spherical", (0.0, 0.0, 0.084887)),
              ("right_knee", 3, "revolute", (0.0, -0.421546, 0.0)),
              ("right_ankle", 4, "spherical", (0.0, -0.409870, 0.0)))
_RIGHT_ARM = (("right_shoulder", 1, "spherical", (-0.02405, 0.24350, 0.18311)),
              ("right_elbow", 6, "revolute", (0.0, -0.274788, 0.0)),
              ("right_wrist", 7, "fixed", (0.0, -0.258947, 0.0)))
_HUMANOID = (
    (("root", -1, "root", (0.0, 0.0, 0.0)),
     ("chest", 0, "spherical", (0.0, 0.236151, 0.0)),
     ("neck", 1, "spherical", (0.0, 0.223894, 0.0)))
    + _RIGHT_LEG + _RIGHT_ARM
    + tuple((n.replace("right", "left"), p + (6 if p >= 3 else 0), k, (x, y, -z))
            for n, p, k, (x, y, z) in _RIGHT_LEG + _RIGHT_ARM)
)
HUMANOID = KeyframeLayout(
    name="humanoid",
    joint_names=tuple(j[0] for j in _HUMANOID),
    parents=tuple(j[1] for j in _HUMANOID),
    kinds=tuple(j[2] for j in _HUMANOID),
    offsets=tuple(j[3] for j in _HUMANOID),
)

LAYOUTS: dict[str, KeyframeLayout] = {"humanoid": HUMANOID}


def get_layout(layout: str | KeyframeLayout) -> KeyframeLayout:
    """A layout object, or one by name: "humanoid" here, or any character's (biped, trex)."""
    if isinstance(layout, KeyframeLayout):
        return layout
    if layout in LAYOUTS:
        return LAYOUTS[layout]
    from . import characters  # the characters own their layouts; imported late, they import this module

    found = characters.layout(layout) if layout in characters.NAMES else None
    if found is None:
        known = sorted(set(LAYOUTS) | {n for n in characters.NAMES if characters.layout(n) is not None})
        raise ValueError(f"unknown keyframe layout {layout!r}; known: {', '.join(known)}")
    return found


def _unit(path, q: np.ndarray, where: str) -> np.ndarray:
    """Normalise quaternions (F, 4); refuse ones that are far from unit length (not rotations)."""
    n = np.linalg.norm(q, axis=-1)
    bad = np.flatnonzero(~((n > 0.9) & (n < 1.1)))
    if len(bad):
        raise MotionFormatError(path, f"quaternion of norm {n[bad[0]]:.4g} is not a rotation",
                                field=f"Frames[{bad[0]}] {where}")
    return q / n[:, None]


def load_keyframes(path: str | Path, layout: str | KeyframeLayout = "humanoid", fps: float | None = None) -> Clip:
    """Read a keyframe clip. Units and axes stay the file's (DeepMimic: metres, y-up).

    fps: frame rate of the returned clip. None keeps the keyframes as frames when their
    durations are equal, and samples keyframes of varying duration at ``DEFAULT_FPS`` (the
    control rate). Given, the keyframes are interpolated (slerp, linear) to that rate.
    """
    path = Path(path)
    lay = get_layout(layout)
    try:
        doc = json.loads(path.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as e:
        raise MotionFormatError(path, f"not valid JSON: {e.msg}", line=e.lineno) from None
    except UnicodeDecodeError:
        raise MotionFormatError(path, "not a text file") from None
    if not isinstance(doc, dict):
        raise MotionFormatError(path, "expected a JSON object with \"Frames\"")
    loop = doc.get("Loop", "none")
    if loop in ("wrap", True):
        loop = True
    elif loop in ("none", False):
        loop = False
    else:
        raise MotionFormatError(path, f"must be \"wrap\", \"none\", true or false, found {loop!r}", field="Loop")
    frames = doc.get("Frames")
    if not isinstance(frames, list):
        raise MotionFormatError(path, "missing or not a list", field="Frames")
    size = lay.frame_size
    for i, f in enumerate(frames):
        if not isinstance(f, list) or len(f) != size:
            n = len(f) if isinstance(f, list) else type(f).__name__
            raise MotionFormatError(path, f"has {n} values, the {lay.name} layout needs {size}", field=f"Frames[{i}]")
    try:
        data = np.array(frames, dtype=np.float64).reshape(len(frames), size)
    except (TypeError, ValueError):
        i = next(i for i, f in enumerate(frames) if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in f))
        raise MotionFormatError(path, "holds a value that is not a number", field=f"Frames[{i}]") from None
    if not np.isfinite(data).all():
        i, c = np.argwhere(~np.isfinite(data))[0]
        raise MotionFormatError(path, "holds a value that is not finite", field=f"Frames[{i}][{c}]")
    if len(frames) == 0:
        raise MotionFormatError(path, "is empty: a keyframe clip needs at least one frame", field="Frames")
    F, J = len(data), len(lay.joint_names)
    durations = data[:, 0]
    if F > 1 and np.any(durations[:-1] <= 0):
        i = int(np.flatnonzero(durations[:-1] <= 0)[0])
        raise MotionFormatError(path, f"duration {durations[i]} must be positive", field=f"Frames[{i}][0]")
    root = data[:, 1:4]
    rotations = np.empty((F, J, 4))
    col = 4
    for j, kind in enumerate(lay.kinds):
        name = lay.joint_names[j]
        if kind in ("root", "spherical"):
            rotations[:, j] = _unit(path, data[:, col:col + 4], f"{name} rotation")
            col += 4
        elif kind == "revolute":
            rotations[:, j] = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), data[:, col])
            col += 1
        else:
            rotations[:, j] = quat.IDENTITY
    times = np.concatenate([[0.0], np.cumsum(durations[:-1])])
    uniform = F < 2 or np.allclose(durations[:-1], durations[0], rtol=1e-4, atol=0)
    frame_time = float(np.median(durations[:-1])) if F > 1 else (float(durations[0]) if durations[0] > 0 else 1 / 30)
    clip = Clip(lay.skeleton(), frame_time, root, rotations, loop=loop, units="m", up=lay.up, name=path.stem)
    if fps is None and uniform:
        return clip
    if fps is None:
        fps = DEFAULT_FPS
    if F < 2:
        return Clip(clip.skeleton, 1.0 / fps, root, rotations, loop=loop, units="m", up=lay.up, name=path.stem)
    target = np.arange(int(np.floor(times[-1] * fps + 1e-9)) + 1) / fps
    i = np.clip(np.searchsorted(times, target, side="right") - 1, 0, F - 2)
    u = i + (target - times[i]) / (times[i + 1] - times[i])
    u = np.where(np.abs(u - np.round(u)) < 1e-9, np.round(u), u)
    root, rotations, _ = interpolate(root, rotations, None, u)
    return Clip(clip.skeleton, 1.0 / fps, root, rotations, loop=loop, units="m", up=lay.up, name=path.stem)


def keyframe_frames(clip: Clip, layout: str | KeyframeLayout = "humanoid") -> np.ndarray:
    """The clip as keyframe rows (F, frame size): duration, root, then each joint per layout.

    Raises ValueError naming the joint when the clip lacks a layout joint, or moves a revolute
    joint off its axis or a fixed joint at all (those cannot be written without loss).
    """
    lay = get_layout(layout)
    missing = [n for n in lay.joint_names if n not in clip.joint_names]
    if missing:
        raise ValueError(f"clip {clip.name!r} lacks the {lay.name} layout's joints {', '.join(missing)}; "
                         "retarget it onto the character first")
    F = clip.num_frames
    cols = [np.full((F, 1), clip.frame_time), clip.root_translation]
    for name, kind in zip(lay.joint_names, lay.kinds):
        q = quat.canonical(clip.rotations[:, clip.skeleton.index(name)])
        if kind in ("root", "spherical"):
            cols.append(q)
        elif kind == "revolute":
            off = np.abs(q[:, 1:3]).max(initial=0.0)
            if off > 1e-6:
                raise ValueError(f"joint {name!r} is revolute (about z) in the {lay.name} layout but the clip "
                                 f"rotates it off that axis (by {2 * off:.3g} rad)")
            cols.append(2.0 * np.arctan2(q[:, 3:4], q[:, 0:1]))
        elif not np.allclose(q[:, 0], 1.0, atol=1e-9):
            raise ValueError(f"joint {name!r} is fixed in the {lay.name} layout but the clip rotates it")
    return np.concatenate(cols, axis=1)


def save_keyframes(clip: Clip, path: str | Path, layout: str | KeyframeLayout = "humanoid") -> None:
    """Write a clip as a keyframe JSON file (atomically), one frame a line as DeepMimic does."""
    rows = keyframe_frames(clip, layout)
    lines = ",\n".join("\t\t[" + ", ".join(f"{v:.10g}" for v in row) + "]" for row in rows.tolist())
    text = '{\n\t"Loop": "%s",\n\t"Frames":\n\t[\n%s\n\t]\n}\n' % ("wrap" if clip.loop else "none", lines)
    atomic_write_text(path, text)
