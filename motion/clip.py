"""Clip: a skeleton plus its motion, with forward kinematics and the operations on motion."""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from . import quaternion as quat
from .skeleton import Skeleton

#: Metres per unit. "cmu" is the cgspeed CMU conversion's unit, (1 / 0.45) inch.
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048, "cmu": 0.0254 / 0.45}
#: Height of a standing adult, the prior that unit guessing compares skeletons with.
NOMINAL_HEIGHT_M = 1.7
_AXIS = {"x": 0, "y": 1, "z": 2}
# Rotations that take the named up axis onto +z (w, x, y, z).
_TO_Z_UP = {
    "z": quat.IDENTITY,
    "y": np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]),   # +90 deg about x: y -> z
    "x": np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]),  # -90 deg about y: x -> z
}


@dataclass(eq=False)
class Clip:
    """Motion of a skeleton sampled at a fixed frame time.

    frame_time: seconds between frames.
    root_translation: (F, 3) root position, file units, file axes (the file's world frame).
    rotations: (F, J, 4) local joint rotations, unit quaternions (w, x, y, z), child to parent.
    translations: (F, J, 3) local joint translations where the file animates a non-root joint's
        position (they then replace the OFFSETs), else None. The root column is not used:
        ``root_translation`` is the root's position.
    loop: whether the motion is cyclic (keyframe ``"Loop": "wrap"``).
    units, up: what is known of the clip's length unit ("m", "cm", ...) and up axis ("y", "z");
        None when the file did not say. Conversions set them.
    """

    skeleton: Skeleton
    frame_time: float
    root_translation: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray | None = None
    loop: bool = False
    units: str | None = None
    up: str | None = None
    name: str = ""

    def __post_init__(self):
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64).reshape(-1, 3)
        F, J = len(self.root_translation), self.skeleton.num_joints
        self.rotations = np.asarray(self.rotations, dtype=np.float64).reshape(F, J, 4)
        if self.translations is not None:
            self.translations = np.asarray(self.translations, dtype=np.float64).reshape(F, J, 3)
        if not (np.isfinite(self.frame_time) and self.frame_time > 0):
            raise ValueError(f"clip {self.name!r}: frame_time must be a positive number, got {self.frame_time}")
        self.frame_time = float(self.frame_time)

    # --- facts ----------------------------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.skeleton.joint_names

    @property
    def parents(self) -> np.ndarray:
        return self.skeleton.parents

    @property
    def num_frames(self) -> int:
        return len(self.root_translation)

    @property
    def num_joints(self) -> int:
        return self.skeleton.num_joints

    @property
    def fps(self) -> float:
        """Frames per second, snapped to a whole number when the file rounded its frame time
        (``Frame Time: .0083333`` is 120 fps)."""
        raw = 1.0 / self.frame_time
        whole = round(raw)
        return float(whole) if whole > 0 and abs(raw - whole) <= 1e-4 * raw else raw

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return max(self.num_frames - 1, 0) / self.fps

    # --- forward kinematics ---------------------------------------------------------------

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 4) and positions (F, J, 3), file units and axes.

        Vectorised over frames, and over all joints of one depth at a time, on contiguous
        (component, joint, frame) arrays: gathering a depth's parents copies whole rows.
        """
        F, J = self.num_frames, self.num_joints
        rot = np.empty((4, J, F))
        pos = np.empty((3, J, F))
        local_rot = np.ascontiguousarray(self.rotations.transpose(2, 1, 0))
        rot[:, 0] = local_rot[:, 0]
        pos[:, 0] = self.root_translation.T
        if self.translations is not None:
            local_tr = np.ascontiguousarray(self.translations.transpose(2, 1, 0))
        else:
            local_tr = self.skeleton.offsets.T[:, :, None]
        parents = self.skeleton.parents
        for joints in self.skeleton.levels:
            p = parents[joints]
            prot = rot[:, p]
            rot[:, joints] = quat.multiply_components(prot, local_rot[:, joints])
            pos[:, joints] = pos[:, p] + quat.rotate_components(prot, local_tr[:, joints])
        return rot.transpose(2, 1, 0), pos.transpose(2, 1, 0)

    def global_positions(self) -> np.ndarray:
        """(F, J, 3) joint positions, file units, the file's world frame."""
        return self.global_transforms()[1]

    def global_rotations(self) -> np.ndarray:
        """(F, J, 4) joint world rotations (w, x, y, z)."""
        return self.global_transforms()[0]

    def end_site_positions(self) -> np.ndarray:
        """(F, E, 3) End Site positions, file units, world frame."""
        rot, pos = self.global_transforms()
        p = self.skeleton.end_site_parents
        return pos[:, p] + quat.rotate(rot[:, p], self.skeleton.end_site_offsets[None])

    def height(self, up: str | None = None) -> float:
        """Skeleton height in file units: the extent along the up axis of the tallest frame's
        joints and End Sites, taking the rest pose where the clip has no frames."""
        axis = _AXIS[up or self.up or guess_up_axis(self)]
        if self.num_frames == 0:
            rest, ends = self.skeleton.rest_positions()
            pts = np.concatenate([rest, ends])[None]
        else:
            step = max(1, self.num_frames // 200)  # a sample of frames is enough for a height
            sub = self.slice(0, None, step)
            pts = np.concatenate([sub.global_positions(), sub.end_site_positions()], axis=1)
        extent = pts[..., axis].max(axis=1) - pts[..., axis].min(axis=1)
        return float(np.median(extent))

    # --- operations -----------------------------------------------------------------------

    def slice(self, start: int = 0, stop: int | None = None, step: int = 1) -> "Clip":
        """Frames ``start:stop:step`` (Python slice semantics)."""
        s = slice(start, stop, step)
        tr = None if self.translations is None else self.translations[s].copy()
        return replace(self, frame_time=self.frame_time * step, root_translation=self.root_translation[s].copy(),
                       rotations=self.rotations[s].copy(), translations=tr,
                       loop=self.loop and start == 0 and stop is None and step == 1)

    def resample(self, fps: float) -> "Clip":
        """The clip at ``fps`` frames per second over the same time span.

        Rotations are slerped, translations interpolated linearly. Frames whose time coincides
        with an original frame are that frame exactly (e.g. every 4th frame for 120 -> 30 fps).
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        if self.num_frames <= 1:
            return replace(self, frame_time=1.0 / fps)
        count = int(np.floor((self.num_frames - 1) * fps / self.fps + 1e-9)) + 1
        u = np.arange(count) * (self.fps / fps)
        rounded = np.round(u)
        u = np.where(np.abs(u - rounded) < 1e-9, rounded, u)
        return self._sample(u, frame_time=1.0 / fps)

    def _sample(self, u: np.ndarray, frame_time: float) -> "Clip":
        root, rot, tr = interpolate(self.root_translation, self.rotations, self.translations, u)
        return replace(self, frame_time=frame_time, root_translation=root, rotations=rot, translations=tr)

    def lateral_axis(self) -> int:
        """The axis (0, 1, 2) of the mirror: the skeleton's (the hips' separation in the rest
        pose, DeepMimic's z for its clips) unless that is the clip's up axis, as in a
        bones-along-X rest pose (Bandai Namco's), which says nothing of which way the body
        faces; then the hips' separation in the first frame. Always a horizontal axis."""
        axis = self.skeleton.lateral_axis()
        up = _AXIS[(self.up or guess_up_axis(self)).lower()]
        if axis == up and self.num_frames:
            axis = self.skeleton.lateral_axis(self.slice(0, 1).global_positions()[0])
        return axis

    def mirror(self, axis: int | str | None = None) -> "Clip":
        """Reflect across the sagittal plane and swap left and right joints by name.

        axis: the lateral axis (0/1/2 or "x"/"y"/"z") whose coordinate is negated; by default the
        one ``lateral_axis`` names (a horizontal axis). The result's world
        positions are exactly the reflection of the original's with left and right exchanged;
        the skeleton is mirrored too (a left bone takes its right counterpart's offset), so a
        symmetric skeleton is unchanged.
        """
        sk = self.skeleton
        if axis is None:
            axis = self.lateral_axis()
        elif isinstance(axis, str):
            axis = _AXIS[axis.lower()]
        perm = sk.mirror_map
        sign = np.ones(3)
        sign[axis] = -1.0
        mirrored = Skeleton(sk.joint_names, sk.parents, sk.offsets[perm] * sign, sk.channels,
                            perm[sk.end_site_parents], sk.end_site_offsets * sign)
        tr = None if self.translations is None else self.translations[:, perm] * sign
        return replace(self, skeleton=mirrored, root_translation=self.root_translation * sign,
                       rotations=quat.reflect(self.rotations[:, perm], axis), translations=tr)

    def scaled(self, factor: float) -> "Clip":
        """Every length multiplied by ``factor``."""
        tr = None if self.translations is None else self.translations * factor
        return replace(self, skeleton=self.skeleton.scaled(factor), root_translation=self.root_translation * factor,
                       translations=tr)

    def to_metres(self, units: str | float = "auto") -> "Clip":
        """The clip in metres. units: the clip's unit ("m", "cm", "mm", "in", "ft", "cmu"),
        metres per unit as a number, or "auto" to use ``self.units`` or else guess from height."""
        if units == "auto":
            units = self.units or guess_units(self)[0]
        if isinstance(units, str):
            if units not in UNIT_SCALES:
                raise ValueError(f"unknown unit {units!r}; expected one of {', '.join(UNIT_SCALES)} or a number")
            scale = UNIT_SCALES[units]
        else:
            scale = float(units)
        out = self.scaled(scale)
        out.units = "m"
        return out

    def to_up(self, up: str = "z", from_up: str | None = None) -> "Clip":
        """The clip with ``up`` ("x", "y" or "z") as its up axis. from_up: the clip's up axis;
        by default ``self.up``, else a guess from the skeleton (see ``guess_up_axis``).

        The whole clip is expressed in the rotated world: offsets, translations and every local
        rotation are conjugated, so the rest pose stands upright along the new axis too.
        """
        from_up = (from_up or self.up or guess_up_axis(self)).lower()
        for a in (up, from_up):
            if a not in _TO_Z_UP:
                raise ValueError(f"unknown up axis {a!r}; expected x, y or z")
        r = quat.multiply(quat.conjugate(_TO_Z_UP[up]), _TO_Z_UP[from_up])
        rot = quat.multiply(quat.multiply(r, self.rotations), quat.conjugate(r))
        tr = None if self.translations is None else quat.rotate(r, self.translations)
        return replace(self, skeleton=self.skeleton.rotated(r), root_translation=quat.rotate(r, self.root_translation),
                       rotations=rot, translations=tr, up=up)

    def to_z_up(self, from_up: str | None = None) -> "Clip":
        """``to_up("z", from_up)``: MuJoCo's and the characters' convention."""
        return self.to_up("z", from_up)

    def concatenate(self, *others: "Clip") -> "Clip":
        return concatenate((self, *others))


def interpolate(root: np.ndarray, rotations: np.ndarray, translations: np.ndarray | None,
                u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Frames at fractional source indices ``u`` (G,) in [0, F - 1], F >= 2.

    root (F, 3) and translations (F, J, 3) | None linearly, rotations (F, J, 4) by slerp;
    where ``u`` is a whole number the source frame is returned exactly.
    """
    F = len(root)
    i = np.clip(np.floor(u).astype(np.int64), 0, F - 2)
    a = np.clip(u - i, 0.0, 1.0)
    # (1 - a) x0 + a x1, not x0 + a (x1 - x0): exact at a = 1 too (the last frame, i = F - 2).
    out_root = (1.0 - a[:, None]) * root[i] + a[:, None] * root[i + 1]
    out_rot = quat.slerp(rotations[i], rotations[i + 1], np.broadcast_to(a[:, None], (len(u), rotations.shape[1])))
    out_tr = None
    if translations is not None:
        out_tr = (1.0 - a[:, None, None]) * translations[i] + a[:, None, None] * translations[i + 1]
    return out_root, out_rot, out_tr


def concatenate(clips: Sequence[Clip]) -> Clip:
    """Clips of one skeleton and frame time, one after another (root positions as they are)."""
    if not clips:
        raise ValueError("concatenate needs at least one clip")
    first = clips[0]
    for c in clips[1:]:
        if not c.skeleton.same_as(first.skeleton):
            raise ValueError(f"cannot concatenate {c.name!r}: its skeleton differs from {first.name!r}'s")
        if abs(c.fps - first.fps) > 1e-9 * first.fps:
            raise ValueError(f"cannot concatenate {c.name!r} at {c.fps:g} fps after {first.name!r} at "
                             f"{first.fps:g} fps; resample first")
    any_tr = any(c.translations is not None for c in clips)
    tr = None
    if any_tr:
        tr = np.concatenate([c.translations if c.translations is not None
                             else np.broadcast_to(c.skeleton.offsets, (c.num_frames,) + c.skeleton.offsets.shape)
                             for c in clips])
    return replace(first, root_translation=np.concatenate([c.root_translation for c in clips]),
                   rotations=np.concatenate([c.rotations for c in clips]), translations=tr, loop=False)


def guess_up_axis(clip: Clip) -> str:
    """The up axis of a clip's world: the axis of largest extent between head-like and
    foot-like joints in the first frame (rest pose if none); "y", BVH's convention, when the
    names say nothing."""
    names = clip.joint_names
    heads = [j for j, n in enumerate(names) if re.search(r"head|neck", n, re.I)]
    feet = [j for j, n in enumerate(names) if re.search(r"foot|ankle|toe", n, re.I)]
    if not heads or not feet:
        return "y"
    pos = clip.slice(0, 1).global_positions()[0] if clip.num_frames else clip.skeleton.rest_positions()[0]
    d = pos[heads].mean(axis=0) - pos[feet].mean(axis=0)
    axis = int(np.argmax(np.abs(d)))
    return "xyz"[axis]


def guess_units(clip: Clip, up: str | None = None) -> tuple[str, float]:
    """(unit, height in metres under that unit): the unit that makes the skeleton's height
    closest to a standing adult's (1.7 m). A guess: a T-Rex or a child needs ``units=``."""
    h = clip.height(up)
    if not h > 0:
        return "m", 0.0
    best = min(UNIT_SCALES, key=lambda u: abs(np.log(h * UNIT_SCALES[u] / NOMINAL_HEIGHT_M)))
    return best, h * UNIT_SCALES[best]
