"""retarget/: motion from mocap skeletons and keyframe clips onto the MuJoCo characters.

``retarget(clip, character)`` gives a ``CharacterMotion``; ``drop_joints`` makes the biped's
motion from the humanoid's by copying the coordinates the biped keeps.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from motion import Clip
from motion import characters as chars
from motion.characters import Character, CharacterMotion, finite_difference_qvel, motion_from_clip

from . import joint_maps
from .quality import Quality, foot_bottoms, measure
from .solve import character_leg_length, check_bones, leg_length, prepare, solve_humanoid

MOCAP_CHARACTERS = ("humanoid", "biped")
GROUND_QUANTILE = 0.05


def retarget(clip: Clip, character: str | Character = "humanoid", joint_map: str | Path | None = None,
             fps: float = 30.0, units: str | float | None = None, up: str | None = None) -> CharacterMotion:
    """``clip`` on ``character`` at ``fps``. A keyframe clip of the character's own layout
    (DeepMimic's humanoid clips) converts exactly; a mocap skeleton is retargeted with
    ``joint_map`` (a preset: "cmu", "mixamo", "meta", "rokoko", or a TOML path; guessed
    when None). units/up: the source's, when the guesses are wrong."""
    return retarget_with_quality(clip, character, joint_map, fps, units, up)[0]


def retarget_with_quality(clip: Clip, character: str | Character = "humanoid", joint_map: str | Path | None = None,
                          fps: float = 30.0, units: str | float | None = None,
                          up: str | None = None) -> tuple[CharacterMotion, Quality | None]:
    """``retarget`` and the quality report (None for an exact keyframe conversion)."""
    char = chars.load(character) if isinstance(character, str) else character
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    if clip.num_frames < 2:
        raise ValueError(f"clip {clip.name!r} has {clip.num_frames} frames; retargeting needs at least 2")
    if char.layout is not None and all(n in clip.joint_names for n in char.layout.joint_names):
        return motion_from_clip(char, clip, fps, source=clip.name), None
    for other in chars.NAMES:
        lay = chars.layout(other)
        if other != char.name and lay is not None and set(lay.joint_names) == set(clip.joint_names):
            raise ValueError(f"clip {clip.name!r} is a {other} keyframe clip, not motion for the {char.name}: "
                             f"retarget it onto the {other}")
    if char.name not in MOCAP_CHARACTERS:
        raise ValueError(f"mocap retargeting targets {' and '.join(MOCAP_CHARACTERS)}; the {char.name}'s motion comes "
                         "from its keyframe clips")
    if char.name == "biped":
        human, quality = retarget_with_quality(clip, "humanoid", joint_map, fps, units, up)
        return drop_joints(human, to=char), quality
    role_map = joint_maps.resolve(clip.skeleton, joint_map or joint_maps.guess_preset(clip.skeleton))
    roles = role_map.points
    src = prepare(without_reference_pose(clip), units, up).resample(fps)
    positions = joint_maps.points(src, role_map)
    check_bones(positions, roles, role_map.point_names)
    positions *= character_leg_length(char) / leg_length(positions, roles)
    qpos, limit_excess = solve_humanoid(char, positions, roles)
    # One vertical shift for the whole clip: the lowest foot point meets the ground in a typical
    # frame (the 5th percentile of each frame's lowest foot point), so that one odd frame (CMU's
    # leading T-pose) cannot lift or sink the whole clip; what remains shows as penetration.
    lift = -float(np.quantile(foot_bottoms(char, char.forward_kinematics(qpos)).min(axis=1), GROUND_QUANTILE))
    qpos[:, 2] += lift
    positions[..., 2] += lift
    fk = char.forward_kinematics(qpos)
    targets = {f"{s}_{b}": positions[:, roles[f"{s}_{r}"]] for s in ("left", "right")
               for b, r in (("ankle", "ankle"), ("wrist", "wrist"))}
    targets["neck#head"] = positions[:, roles["head"]]
    lateral = positions[:, roles["left_hip"]] - positions[:, roles["right_hip"]]
    source_forward = np.cross(lateral, np.array([0.0, 0.0, 1.0]))
    quality = measure(char, fk, fps, targets, source_forward, limit_excess, role_map.map_name, role_map.toe_notes)
    motion = CharacterMotion(char.name, qpos, finite_difference_qvel(char.model, qpos, fps), fps, clip.name, clip.loop)
    return motion, quality


def motion_from_file(path: str | Path, character: Character, fps: float = 30.0) -> CharacterMotion:
    """A motion of ``character`` from any motion file: a character-motion .npz as it is (checked
    to fit the character), anything else (BVH, keyframes in the character's own layout, clip
    .npz) retargeted at ``fps``. The biped also takes the humanoid's motions (character-motion
    .npz or keyframes in the humanoid's layout): the paper's biped clips are the humanoid's
    with the upper body dropped (``drop_joints``)."""
    return motion_from_file_with_quality(path, character, fps)[0]


def motion_from_file_with_quality(path: str | Path, character: Character, fps: float = 30.0,
                                  joint_map: str | Path | None = None, units: str | float | None = None,
                                  up: str | None = None, layout: str | None = None
                                  ) -> tuple[CharacterMotion, Quality | None]:
    """``motion_from_file`` and the quality report (None where no mocap was retargeted).
    joint_map, units, up: as ``retarget``; layout: of a keyframe file, when not the character's."""
    import motion
    from motion.characters.character_motion import is_character_motion

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if is_character_motion(path):
        loaded = CharacterMotion.load(path)
        if character.name == "biped" and loaded.character == "humanoid":
            return drop_joints(loaded, character), None
        loaded.check_for(character)
        return loaded, None
    kind = motion.formats.format_of(path)  # an unknown extension fails before any work
    # A keyframe file is in the character's own layout (a T-Rex clip has 72 numbers a frame).
    own = layout or (character.layout.name if character.layout is not None else "humanoid")
    try:
        clip = motion.load(path, layout=own)
    except motion.MotionFormatError as own_layout:
        if character.name != "biped" or kind != "keyframes" or layout is not None:
            raise
        try:
            humanoid = motion.load(path, layout="humanoid")
        except motion.MotionFormatError:
            raise own_layout from None
        return drop_joints(retarget(humanoid, chars.load("humanoid"), fps=fps), character), None
    return retarget_with_quality(clip, character, joint_map, fps, units, up)


def without_reference_pose(clip: Clip, jump: float = 10.0) -> Clip:
    """The clip without a leading reference pose: a first frame that jumps ``jump`` times
    further than the clip's median frame-to-frame motion is a converter's T-pose (CMU's cgspeed
    files start with one), not motion."""
    if clip.num_frames < 4:
        return clip
    head = clip.slice(0, min(clip.num_frames, 64)).global_positions()
    steps = np.linalg.norm(np.diff(head, axis=0), axis=-1).mean(axis=1)
    typical = np.median(steps[1:])
    return clip.slice(1) if steps[0] > jump * max(typical, 1e-12) else clip


def drop_joints(motion: CharacterMotion, to: str | Character = "biped") -> CharacterMotion:
    """The paper's biped motion from a humanoid one: every joint the target has is copied
    from the same-named joint (qpos and qvel, exactly); nothing else changes."""
    target = chars.load(to) if isinstance(to, str) else to
    source = chars.load(motion.character)
    motion.check_for(source)
    sm, tm = source.model, target.model
    qpos = np.empty((motion.num_frames, tm.nq))
    qvel = np.empty((motion.num_frames, tm.nv))
    for j in range(tm.njnt):
        name = tm.joint(j).name
        s = sm.joint(name).id if name in [sm.joint(i).name for i in range(sm.njnt)] else -1
        if s < 0:
            raise ValueError(f"the {target.name} joint {name!r} is not in the {source.name}: cannot drop joints onto it")
        nq = (sm.jnt_qposadr[s + 1] if s + 1 < sm.njnt else sm.nq) - sm.jnt_qposadr[s]
        nv = (sm.jnt_dofadr[s + 1] if s + 1 < sm.njnt else sm.nv) - sm.jnt_dofadr[s]
        qpos[:, tm.jnt_qposadr[j]:tm.jnt_qposadr[j] + nq] = motion.qpos[:, sm.jnt_qposadr[s]:sm.jnt_qposadr[s] + nq]
        qvel[:, tm.jnt_dofadr[j]:tm.jnt_dofadr[j] + nv] = motion.qvel[:, sm.jnt_dofadr[s]:sm.jnt_dofadr[s] + nv]
    return CharacterMotion(target.name, qpos, qvel, motion.fps, motion.source, motion.loop)


__all__ = ["retarget", "retarget_with_quality", "drop_joints", "motion_from_file", "motion_from_file_with_quality",
           "Quality", "joint_maps"]
