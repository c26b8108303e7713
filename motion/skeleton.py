"""The joint hierarchy of a motion: names, parents, offsets and channel layout."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import quaternion as quat

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS


@dataclass(eq=False)
class Skeleton:
    """A tree of joints, listed parents first (BVH file order, End Sites excluded).

    joint_names: (J,) names. parents: (J,) int, -1 for the root (joint 0).
    offsets: (J, 3) translation of each joint from its parent in the parent's frame, file units
        (the root's offset is its rest position).
    channels: per joint, the BVH channel names in file order, e.g.
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation").
    end_site_parents: (E,) joint index of each End Site; end_site_offsets: (E, 3) file units.
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_site_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self):
        self.joint_names = tuple(self.joint_names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.channels = tuple(tuple(c) for c in self.channels)
        self.end_site_parents = np.asarray(self.end_site_parents, dtype=np.int64).reshape(-1)
        self.end_site_offsets = np.asarray(self.end_site_offsets, dtype=np.float64).reshape(-1, 3)
        J = len(self.joint_names)
        if not (len(self.parents) == len(self.offsets) == len(self.channels) == J) or J == 0:
            raise ValueError("skeleton: names, parents, offsets and channels must have one entry per joint")
        if self.parents[0] != -1 or np.any(self.parents[1:] < 0) or np.any(self.parents[1:] >= np.arange(1, J)):
            raise ValueError("skeleton: joint 0 must be the only root and every parent must precede its child")

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def rotation_order(self, j: int) -> str:
        """The rotation channels of joint ``j`` as axis letters in file order, e.g. "ZYX"."""
        return "".join(c[0].upper() for c in self.channels[j] if c in ROTATION_CHANNELS)

    def position_axes(self, j: int) -> list[int]:
        """Indices (0=x, 1=y, 2=z) of the position channels of joint ``j``, in file order."""
        return [POSITION_CHANNELS.index(c) for c in self.channels[j] if c in POSITION_CHANNELS]

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @cached_property
    def levels(self) -> list[np.ndarray]:
        """Joint indices grouped by depth below the root, for FK one depth at a time."""
        depth = np.zeros(self.num_joints, dtype=np.int64)
        for j in range(1, self.num_joints):
            depth[j] = depth[self.parents[j]] + 1
        return [np.flatnonzero(depth == d) for d in range(1, int(depth.max(initial=0)) + 1)]

    def same_as(self, other: "Skeleton", atol: float = 1e-9) -> bool:
        return (self.joint_names == other.joint_names and np.array_equal(self.parents, other.parents)
                and np.allclose(self.offsets, other.offsets, atol=atol))

    def rest_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint and End Site positions with every rotation at identity, root at its offset.

        Returns (joints (J, 3), end sites (E, 3)), file units, file axes.
        """
        pos = np.zeros((self.num_joints, 3))
        pos[0] = self.offsets[0]
        for j in range(1, self.num_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        ends = pos[self.end_site_parents] + self.end_site_offsets
        return pos, ends

    def scaled(self, factor: float) -> "Skeleton":
        return Skeleton(self.joint_names, self.parents, self.offsets * factor, self.channels,
                        self.end_site_parents, self.end_site_offsets * factor)

    def rotated(self, q: np.ndarray) -> "Skeleton":
        """The same skeleton with every offset rotated by the unit quaternion ``q`` (4,)."""
        return Skeleton(self.joint_names, self.parents, quat.rotate(q, self.offsets), self.channels,
                        self.end_site_parents, quat.rotate(q, self.end_site_offsets))

    # --- left and right -------------------------------------------------------------------

    @cached_property
    def mirror_map(self) -> np.ndarray:
        """(J,) index of each joint's left/right counterpart (itself for central joints).

        Counterparts are found by name (Left/Right, left_/right_, L/R prefixes such as CMU's
        LHipJoint, _L/.L suffixes) and must mirror the tree: the counterpart's parent is the
        parent's counterpart.
        """
        perm = np.arange(self.num_joints)
        lookup = {n: i for i, n in enumerate(self.joint_names)}
        for j, name in enumerate(self.joint_names):
            for other in swap_side_candidates(name):
                if other in lookup:
                    perm[j] = lookup[other]
                    break
        if np.any(perm[perm] != np.arange(self.num_joints)):
            bad = int(np.flatnonzero(perm[perm] != np.arange(self.num_joints))[0])
            raise ValueError(f"left/right joints do not pair up: {self.joint_names[bad]!r}")
        for j in range(1, self.num_joints):
            p, pj = self.parents[perm[j]], self.parents[j]
            if p != perm[pj]:
                raise ValueError(
                    f"left/right joints {self.joint_names[j]!r} and {self.joint_names[perm[j]]!r} "
                    "have parents that are not counterparts; the skeleton cannot be mirrored by name")
        return perm

    def lateral_axis(self, positions: np.ndarray | None = None) -> int:
        """The axis (0, 1, 2) that separates the left and right hips in ``positions`` (J, 3),
        one pose's world joint positions, or in the rest pose when None. Only a T-pose-like rest
        says which way the body faces: in a bones-along-X rest (Bandai Namco's) the hips lie
        apart along the up axis, so a clip asks its first frame (``Clip.lateral_axis``).

        Falls back to the widest-separated left/right pair when no joint looks like a hip.
        """
        perm = self.mirror_map
        pairs = [j for j in range(self.num_joints) if perm[j] > j]
        if not pairs:
            raise ValueError("the skeleton has no left/right joint pairs; give the mirror axis explicitly")
        hips = [j for j in pairs if re.search(r"hip|upleg|thigh|upperleg", self.joint_names[j], re.I)]
        pose = self.rest_positions()[0] if positions is None else np.asarray(positions, dtype=float)
        chosen = hips or pairs
        diff = np.abs(pose[chosen] - pose[perm[chosen]]).sum(axis=0)
        if diff.max() <= 0:
            raise ValueError("left and right joints coincide in the pose; give the mirror axis explicitly")
        return int(np.argmax(diff))


_SIDE_WORDS = (("Left", "Right"), ("left", "right"), ("LEFT", "RIGHT"))


def swap_side_candidates(name: str) -> list[str]:
    """Names the left/right counterpart of joint ``name`` might have, most likely first."""
    out = []
    for a, b in _SIDE_WORDS:
        if a in name:
            out.append(name.replace(a, b))
        if b in name:
            out.append(name.replace(b, a))
    # Single-letter sides at the start of a name part: LHipJoint, lhand, l_hip, Hip_L, hip.l,
    # mixamorig:LArm. Loose on purpose: a swap counts only if the other name exists.
    patterns = [
        (r"(^|[:_.\s|-])([LlRr])(?=[A-Za-z_.\s-])", 2),
        (r"([_.\s-])([LlRr])$", 2),
    ]
    for pattern, group in patterns:
        m = re.search(pattern, name)
        if m:
            s = m.group(group)
            swapped = {"L": "R", "R": "L", "l": "r", "r": "l"}[s]
            out.append(name[:m.start(group)] + swapped + name[m.end(group):])
    return out
