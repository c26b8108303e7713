"""Which source joint plays which part of the body: presets and user TOML maps.

A map names, for each *role* (pelvis, chest, neck, head, and per side hip, knee, ankle, toe,
shoulder, elbow, wrist), the source joint whose position defines it. Presets list candidates in
order of preference; a namespace prefix such as ``mixamorig:`` is ignored when matching. A user
map is a TOML file with a ``[roles]`` table (role = "JointName"), optionally
``preset = "cmu"`` to start from a preset.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from motion import Skeleton

SIDES = ("left", "right")
LIMB_ROLES = ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "wrist")
ROLES = ("pelvis", "chest", "neck", "head") + tuple(f"{s}_{r}" for s in SIDES for r in LIMB_ROLES)


def _sided(left: dict[str, list[str]]) -> dict[str, list[str]]:
    out = {}
    for role, names in left.items():
        out[f"left_{role}"] = names
        out[f"right_{role}"] = [n.replace("Left", "Right") for n in names]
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
}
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


def resolve(skeleton: Skeleton, joint_map: str | Path) -> dict[str, int]:
    """Role -> source joint index. ``joint_map``: a preset name or a TOML file path.

    Raises ValueError listing the roles the map leaves unmapped, and naming the preset that
    covers this skeleton best.
    """
    if isinstance(joint_map, str) and joint_map in PRESETS:
        name, candidates = joint_map, PRESETS[joint_map]
    else:
        path = Path(joint_map)
        if path.suffix.lower() != ".toml" and not path.exists():
            raise ValueError(f"unknown joint map {str(joint_map)!r}: expected a preset "
                             f"({', '.join(sorted(PRESETS))}) or a .toml file")
        name, candidates = str(path), load_map_file(path)
    found, missing = _match(skeleton, candidates)
    if missing:
        scores = {p: len(_match(skeleton, c)[0]) for p, c in PRESETS.items() if p not in ("meta", "rokoko")}
        best = max(scores, key=scores.get)
        raise ValueError(f"joint map {name!r} leaves roles unmapped: {', '.join(missing)} "
                         f"(closest preset: {best!r}, {scores[best]} of {len(ROLES)} roles); "
                         "write a TOML map with a [roles] table for the rest")
    return found


def guess_preset(skeleton: Skeleton) -> str:
    """The preset that maps every role of this skeleton (cmu before mixamo); ValueError if none."""
    for name in ("cmu", "mixamo"):
        if not _match(skeleton, PRESETS[name])[1]:
            return name
    resolve(skeleton, "cmu")  # raises with the roles missing and the closest preset
    raise AssertionError("unreachable")
