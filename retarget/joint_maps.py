"""Which source joint plays which part of the body: presets and user TOML maps.

A map names, for each *role* (pelvis, chest, neck, head, and per side hip, knee, ankle, toe,
shoulder, elbow, wrist), the source joint whose position defines it. Presets list candidates in
order of preference; a namespace prefix such as ``mixamorig:`` is ignored when matching. A user
map is a TOML file with a ``[roles]`` table (role = "JointName"), optionally
``preset = "cmu"`` to start from a preset.

The toes are optional: a skeleton without toe joints (MocapBank's, many game rigs) takes each
toe from its foot's End Site, and where the foot has none the toe is left out and the solver
keeps that foot flat (``retarget/solve.py``).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion import Clip, Skeleton

SIDES = ("left", "right")
LIMB_ROLES = ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "wrist")
ROLES = ("pelvis", "chest", "neck", "head") + tuple(f"{s}_{r}" for s in SIDES for r in LIMB_ROLES)
TOE_ROLES = ("left_toe", "right_toe")  # optional: see the module docstring


def _sided(left: dict[str, list[str]], mark: tuple[str, str] = ("Left", "Right")) -> dict[str, list[str]]:
    """Both sides' candidates from the left's: ``mark`` is how the names say left and right."""
    out = {}
    for role, names in left.items():
        out[f"left_{role}"] = names
        out[f"right_{role}"] = [n.replace(*mark) for n in names]
    return out


PRESETS: dict[str, dict[str, list[str]]] = {
    # CMU in the cgspeed BVH conversion (and the AnimatedDrawings variant of its names).
    "cmu": {
        # cgspeed's Spine1 and Neck sit at one point (the clavicles' root): the chest starts at Spine.
        "pelvis": ["Hips"], "chest": ["Spine", "Chest"], "neck": ["lowerneck", "Neck"],
        "head": ["Head"],
        **_sided({"hip": ["LeftUpLeg", "LeftHip"], "knee": ["LeftLeg", "LeftKnee"],
                  "ankle": ["LeftFoot", "LeftAnkle"], "toe": ["LeftToeBase", "LeftToe"],
                  "shoulder": ["LeftArm", "LeftShoulder"], "elbow": ["LeftForeArm", "LeftElbow"],
                  "wrist": ["LeftHand", "LeftWrist"]}),
    },
    # Mixamo, and the same naming in Meta's and Rokoko's exports.
    "mixamo": {
        "pelvis": ["Hips"], "chest": ["Spine1"], "neck": ["Neck"], "head": ["Head"],
        **_sided({"hip": ["LeftUpLeg"], "knee": ["LeftLeg"], "ankle": ["LeftFoot"], "toe": ["LeftToeBase", "LeftToe"],
                  "shoulder": ["LeftArm"], "elbow": ["LeftForeArm"], "wrist": ["LeftHand"]}),
    },
    # Bandai Namco Research Motion datasets: a static joint_Root above Hips, sides as _L/_R suffixes.
    # Chest (where the clavicles start) is the chest: it stands as far above the hips as the
    # humanoid's chest above its root, 16 cm below Neck (unlike cgspeed's Spine1, at Neck's point).
    "bandai": {
        "pelvis": ["Hips"], "chest": ["Chest"], "neck": ["Neck"], "head": ["Head"],
        **_sided({"hip": ["UpperLeg_L"], "knee": ["LowerLeg_L"], "ankle": ["Foot_L"], "toe": ["Toes_L"],
                  "shoulder": ["UpperArm_L"], "elbow": ["LowerArm_L"], "wrist": ["Hand_L"]}, ("_L", "_R")),
    },
    # Reallusion Character Creator (iClone's CC_Base_* skeleton, CC3/CC4). CC_Base_Hip and
    # CC_Base_Pelvis sit at one point; Spine02 carries the clavicles; the twist and share bones
    # along the limbs are skinning helpers at their joints' points, not joints of the pose.
    "iclone": {
        "pelvis": ["CC_Base_Hip", "CC_Base_Pelvis"], "chest": ["CC_Base_Spine02"],
        "neck": ["CC_Base_NeckTwist01"], "head": ["CC_Base_Head"],
        **_sided({"hip": ["CC_Base_L_Thigh"], "knee": ["CC_Base_L_Calf"], "ankle": ["CC_Base_L_Foot"],
                  "toe": ["CC_Base_L_ToeBase"], "shoulder": ["CC_Base_L_Upperarm"],
                  "elbow": ["CC_Base_L_Forearm"], "wrist": ["CC_Base_L_Hand"]}, ("_L_", "_R_")),
    },
}
#: The order ``guess_preset`` tries presets in (aliases left out).
GUESS_ORDER = ("cmu", "mixamo", "bandai", "iclone")
#: Joints that only one naming scheme has: a skeleton with one tries that preset first. The cmu
#: preset's names also cover a Mixamo skeleton, whose Spine2 cgspeed's CMU lacks.
SIGNATURES = {"mixamo": ("Spine2",), "bandai": ("joint_Root",), "iclone": ("CC_Base_Hip",)}
PRESETS["meta"] = PRESETS["mixamo"]
PRESETS["rokoko"] = PRESETS["mixamo"]


def _bare(name: str) -> str:
    return name.rsplit(":", 1)[-1]


def _match(skeleton: Skeleton, candidates: dict[str, list[str]]) -> tuple[dict[str, int], list[str]]:
    lookup: dict[str, int] = {}
    for i, n in enumerate(skeleton.joint_names):
        lookup.setdefault(n, i)
        lookup.setdefault(_bare(n), i)
    found, missing = {}, []
    for role in ROLES:
        for name in candidates.get(role, []):
            if name in lookup:
                found[role] = lookup[name]
                break
        else:
            missing.append(role)
    return found, missing


def load_map_file(path: Path) -> dict[str, list[str]]:
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the joint map ({e.strerror})") from None
    base = doc.get("preset")
    if base is not None and base not in PRESETS:
        raise ValueError(f"{path}: preset: unknown preset {base!r}; known: {', '.join(PRESETS)}")
    roles = doc.get("roles", {})
    if not isinstance(roles, dict):
        raise ValueError(f"{path}: roles: must be a table of role = \"JointName\"")
    unknown = [r for r in roles if r not in ROLES]
    if unknown:
        raise ValueError(f"{path}: roles.{unknown[0]}: unknown role; roles are {', '.join(ROLES)}")
    out = {r: list(v) for r, v in PRESETS[base].items()} if base else {}
    for role, name in roles.items():
        if not isinstance(name, str):
            raise ValueError(f"{path}: roles.{role}: must be a joint name (a string)")
        out[role] = [name]
    return out


@dataclass(frozen=True)
class RoleMap:
    """Where each role's point is in a source skeleton.

    points: role -> index into the skeleton's points, its ``num_joints`` joints (0..J-1) then
        its End Sites (J + e), as ``points`` lays them out. A toe role is absent when the
        skeleton has neither a toe joint nor an End Site on that foot: the solver then keeps
        the foot flat.
    point_names: (J + E,) names for messages: the joints', then "<joint>'s End Site".
    toe_notes: one line per toe not taken from a toe joint, saying where it came from.
    """

    map_name: str
    points: dict[str, int]
    point_names: tuple[str, ...]
    num_joints: int
    toe_notes: tuple[str, ...] = ()

    @property
    def uses_end_sites(self) -> bool:
        return any(i >= self.num_joints for i in self.points.values())


def points(clip: Clip, roles: RoleMap) -> np.ndarray:
    """(F, P, 3) world positions (file units) of the clip's joints, then of its End Sites where
    ``roles`` uses one: the layout ``RoleMap.points`` indexes."""
    if not roles.uses_end_sites:
        return clip.global_positions()
    return np.concatenate([clip.global_positions(), clip.end_site_positions()], axis=1)


def _candidates(joint_map: str | Path) -> tuple[str, dict[str, list[str]]]:
    if isinstance(joint_map, str) and joint_map in PRESETS:
        return joint_map, PRESETS[joint_map]
    path = Path(joint_map)
    if path.suffix.lower() != ".toml" and not path.exists():
        raise ValueError(f"unknown joint map {str(joint_map)!r}: expected a preset "
                         f"({', '.join(sorted(PRESETS))}) or a .toml file")
    return str(path), load_map_file(path)


def _closest(skeleton: Skeleton) -> tuple[str, int]:
    scores = {p: len(_match(skeleton, PRESETS[p])[0]) for p in GUESS_ORDER}
    best = max(scores, key=scores.get)
    return best, scores[best]


def resolve(skeleton: Skeleton, joint_map: str | Path) -> RoleMap:
    """Where each role is, by ``joint_map``: a preset name or a TOML file path.

    A toe the map does not find is taken from its foot's End Site (the longest, where a foot
    has several), else left out. Raises ValueError listing the other roles the map leaves
    unmapped, and naming the preset that covers this skeleton best.
    """
    name, candidates = _candidates(joint_map)
    found, missing = _match(skeleton, candidates)
    required = [r for r in missing if r not in TOE_ROLES]
    if required:
        best, score = _closest(skeleton)
        raise ValueError(f"joint map {name!r} leaves roles unmapped: {', '.join(required)} "
                         f"(closest preset: {best!r}, {score} of {len(ROLES)} roles); "
                         "write a TOML map with a [roles] table for the rest")
    J = skeleton.num_joints
    point_names = skeleton.joint_names + tuple(f"{skeleton.joint_names[p]}'s End Site"
                                               for p in skeleton.end_site_parents)
    notes = []
    for toe in (r for r in missing if r in TOE_ROLES):
        ankle = found[toe.replace("toe", "ankle")]
        sites = np.flatnonzero(skeleton.end_site_parents == ankle)
        lengths = np.linalg.norm(skeleton.end_site_offsets[sites], axis=-1)
        if len(sites) and lengths.max() > 0:
            found[toe] = J + int(sites[np.argmax(lengths)])
            notes.append(f"{toe}: no toe joint; taken from {point_names[found[toe]]}")
        else:
            notes.append(f"{toe}: no toe joint or End Site on {skeleton.joint_names[ankle]}: the foot is kept flat, "
                         "pointing along the pelvis' heading (its roll over heel and toe is lost)")
    return RoleMap(name, found, point_names, J, tuple(notes))


def guess_preset(skeleton: Skeleton) -> str:
    """The first preset that maps every role of this skeleton, else the first that maps every
    role but the toes, trying those whose ``SIGNATURES`` the skeleton has before the rest of
    ``GUESS_ORDER``; ValueError naming the closest preset if none fits."""
    names = {_bare(n) for n in skeleton.joint_names}
    order = sorted(GUESS_ORDER, key=lambda p: not any(n in names for n in SIGNATURES.get(p, ())))
    matches = {p: _match(skeleton, PRESETS[p])[1] for p in order}
    for p, missing in matches.items():
        if not missing:
            return p
    for p, missing in matches.items():
        if all(r in TOE_ROLES for r in missing):
            return p
    best, score = _closest(skeleton)
    raise ValueError(f"no joint-map preset ({', '.join(GUESS_ORDER)}) fits this skeleton: the closest, {best!r}, "
                     f"maps {score} of {len(ROLES)} roles and leaves unmapped: {', '.join(matches[best])}; "
                     "write a TOML map with a [roles] table (--map FILE.toml)")
