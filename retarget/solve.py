"""Mocap onto the humanoid by aligning bone directions, vectorised over all frames.

For each of the humanoid's bodies a world frame is built from the source's joint positions: a
primary direction along the bone (pelvis to chest, hip to knee, ...) and a secondary one that
fixes the twist (the line between the hips, the knee's bending plane, ...). Each frame is
matched to the same construction on the humanoid's rest pose, so a source in a T-pose, an
A-pose or with bones along +-X all retarget the same way: no local angle is copied.
Spherical joints then become their three hinge angles, knees and elbows the twist about their
hinge (sign kept), every angle clipped to the joint's range, each child solved against its
parent's *clipped* frame so that errors do not accumulate down the chain.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from motion import Clip
from motion import quaternion as quat
from motion.characters import Character
from motion.characters.character_motion import hinge_angles

# The humanoid's rest pose (z-up, x forward, y left): spine and neck up, limbs down, feet forward.
UP, DOWN, LEFT, FORWARD = np.array([0, 0, 1.0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """(F, 3, 3) orthonormal frames, columns (primary, secondary made orthogonal, their cross)."""
    e1 = _normalize(primary)
    e2 = _normalize(secondary - np.sum(secondary * e1, axis=-1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def _align(primary, secondary, rest_primary, rest_secondary) -> np.ndarray:
    """World rotations (F, 3, 3) taking the rest directions onto the source's directions."""
    rest = _frame(rest_primary[None], rest_secondary[None])
    return _frame(primary, secondary) @ np.swapaxes(rest, -1, -2)


def _bend_lateral(upper: np.ndarray, lower: np.ndarray, fallback: np.ndarray, flip: bool) -> np.ndarray:
    """The lateral (+y at rest) axis of a limb from its bending plane, blended towards
    ``fallback`` as the limb straightens and the plane becomes undefined."""
    n = np.cross(lower, upper) if flip else np.cross(upper, lower)
    strength = np.linalg.norm(n, axis=-1, keepdims=True) / np.maximum(
        np.linalg.norm(upper, axis=-1, keepdims=True) * np.linalg.norm(lower, axis=-1, keepdims=True), 1e-12)
    w = np.clip(strength / np.sin(np.radians(25.0)), 0.0, 1.0)
    return _normalize(w * _normalize(n) + (1.0 - w) * _normalize(fallback))


def foot_pitch(ankle: np.ndarray, toe: np.ndarray) -> float:
    """The source foot's pitch (radians, toe down > 0) when it stands flat: the median pitch of
    ankle-to-toe over the frames where that foot is lowest (in contact). Sources place the
    ankle joint above the toe joint; the humanoid's flat foot is horizontal."""
    d = toe - ankle
    pitch = np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=-1))
    low = ankle[:, 2] <= np.quantile(ankle[:, 2], 0.2)
    return float(np.median(pitch[low]))


def _rot_about(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(_normalize(axis) * np.asarray(angle)[..., None]).as_matrix()


def solve_humanoid(character: Character, positions: np.ndarray,
                   roles: dict[str, int]) -> tuple[np.ndarray, dict[str, float]]:
    """qpos (F, nq) of the humanoid for source point ``positions`` (F, P, 3) already in
    metres, z-up and scaled to the character (the root height is not yet set to the ground),
    and per hinge the largest amount (radians) by which its range clipped the source.
    ``roles``: role -> point index; a foot without its toe role is kept flat."""
    P = {role: positions[:, j] for role, j in roles.items()}
    model = character.model
    F = len(positions)
    qpos = np.tile(model.qpos0, (F, 1))
    limits = {}

    def set_hinges(name: str, parent_world: np.ndarray, desired_world: np.ndarray) -> np.ndarray:
        """Hinge angles of body ``name`` making its world frame closest to ``desired_world``
        within the hinges' ranges; returns the world frame the chosen angles actually give."""
        hinges = character.hinges[name]
        local = Rotation.from_matrix(np.swapaxes(parent_world, -1, -2) @ desired_world).as_quat(scalar_first=True)
        ranges = np.array([model.jnt_range[model.joint(h.name).id] for h in hinges])
        angles, excess = limited_angles(local, np.array([h.axis for h in hinges]), ranges)
        actual = parent_world
        for h, a, e in zip(hinges, angles.T, excess):
            limits[h.name] = float(e)
            qpos[:, h.qpos] = a
            actual = actual @ _rot_about(h.axis, a)
        return actual

    pelvis = P["pelvis"]
    hips_lateral = P["left_hip"] - P["right_hip"]
    root = _align(P["chest"] - pelvis, hips_lateral, UP, LEFT)
    qpos[:, 0:3] = pelvis
    qpos[:, 3:7] = quat.canonical(Rotation.from_matrix(root).as_quat(scalar_first=True))

    shoulders_lateral = P["left_shoulder"] - P["right_shoulder"]
    chest = set_hinges("chest", root, _align(P["neck"] - P["chest"], shoulders_lateral, UP, LEFT))
    set_hinges("neck", chest, _align(P["head"] - P["neck"], chest[..., 1], UP, LEFT))

    for side in ("left", "right"):
        hip, knee, ankle = (P[f"{side}_{r}"] for r in ("hip", "knee", "ankle"))
        thigh, shin = knee - hip, ankle - knee
        if f"{side}_toe" in P:
            toe = P[f"{side}_toe"]
            pitch = foot_pitch(ankle, toe)
            # The foot's lateral axis from shin and foot; its flat forward direction undoes the pitch.
            foot = toe - ankle
            foot_lateral = _normalize(np.cross(-shin, foot))
            flat_forward = (_rot_about(foot_lateral, -pitch) @ foot[..., None])[..., 0]
            foot_up = -shin  # the foot rolls sideways with the shin
        else:
            # No toe to say where the foot points: flat on the ground along the pelvis' heading.
            flat_forward = np.cross(hips_lateral, UP)
            foot_up = np.broadcast_to(UP, flat_forward.shape)
        leg_lateral = _bend_lateral(thigh, shin, np.cross(flat_forward, thigh), flip=False)
        thigh_world = set_hinges(f"{side}_hip", root, _align(thigh, leg_lateral, DOWN, LEFT))
        shin_world = set_hinges(f"{side}_knee", thigh_world, _align(shin, thigh_world[..., 1], DOWN, LEFT))
        set_hinges(f"{side}_ankle", shin_world, _align(flat_forward, foot_up, FORWARD, UP))

        shoulder, elbow, wrist = (P[f"{side}_{r}"] for r in ("shoulder", "elbow", "wrist"))
        upper, fore = elbow - shoulder, wrist - elbow
        arm_lateral = _bend_lateral(upper, fore, chest[..., 1], flip=True)
        upper_world = set_hinges(f"{side}_shoulder", chest, _align(upper, arm_lateral, DOWN, LEFT))
        set_hinges(f"{side}_elbow", upper_world, _align(fore, upper_world[..., 1], DOWN, LEFT))
    return qpos, limits


def _wrap_into(angles: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Angles (F, n) shifted by whole turns into [centre - pi, centre + pi) of each range (n, 2)."""
    centre = ranges.mean(axis=1)
    return (angles - centre + np.pi) % (2 * np.pi) - np.pi + centre


def limited_angles(q: np.ndarray, axes: np.ndarray, ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hinge angles (F, n) for rotations ``q`` (F, 4) within ``ranges`` (n, 2), and per hinge the
    largest amount clipped (n,). For three hinges the Euler decomposition has two solutions,
    (a, b, c) and (a + pi, pi - b, c + pi) in unsigned axes: per frame the one needing less
    clipping is kept, so a raised arm is not forced through a limit the other solution avoids."""
    first = _wrap_into(hinge_angles(q, axes), ranges)
    candidates = [first]
    if len(axes) == 3:
        signs = np.array([a[np.argmax(np.abs(a))] for a in axes])
        phi = first * signs
        dual = np.stack([phi[:, 0] + np.pi, np.pi - phi[:, 1], phi[:, 2] + np.pi], axis=1) * signs
        candidates.append(_wrap_into(dual, ranges))
    over = [(np.maximum(ranges[:, 0] - c, 0) + np.maximum(c - ranges[:, 1], 0)) for c in candidates]
    best = np.argmin(np.stack([o.sum(axis=1) for o in over]), axis=0)
    chosen = np.choose(best[:, None], candidates)
    excess = np.choose(best[:, None], over)
    return np.clip(chosen, ranges[:, 0], ranges[:, 1]), excess.max(axis=0, initial=0.0)


def check_bones(positions: np.ndarray, roles: dict[str, int], names: tuple[str, ...]) -> None:
    """Refuse a map whose bones have no length (two roles on one point): no direction to align.
    ``names``: of the points ``roles`` indexes."""
    bones = [("pelvis", "chest"), ("chest", "neck"), ("neck", "head")] + [
        (f"{s}_{a}", f"{s}_{b}") for s in ("left", "right")
        for a, b in (("hip", "knee"), ("knee", "ankle"), ("ankle", "toe"), ("shoulder", "elbow"), ("elbow", "wrist"))]
    for a, b in (bone for bone in bones if bone[1] in roles):
        if np.median(np.linalg.norm(positions[:, roles[b]] - positions[:, roles[a]], axis=-1)) < 1e-6:
            raise ValueError(f"roles {a} ({names[roles[a]]}) and {b} ({names[roles[b]]}) are at the same point: "
                             "map one of them to another joint")


def leg_length(positions: np.ndarray, roles: dict[str, int]) -> float:
    """Hip-knee-ankle bone length, both legs, median over frames, units of ``positions``.

    The retarget scales the source by this ratio: it is the part of a skeleton's height that
    carries the body, so root height and stride stay consistent with the character's legs.
    Heights to the head are not used: exporters put head and neck joints (and head End Sites)
    at very different places (CMU's head End Site ends below the crown)."""
    P = {r: positions[:, j] for r, j in roles.items()}
    legs = [np.linalg.norm(P[f"{s}_knee"] - P[f"{s}_hip"], axis=-1) + np.linalg.norm(P[f"{s}_ankle"] - P[f"{s}_knee"], axis=-1)
            for s in ("left", "right")]
    return float(np.median(np.concatenate(legs)))


def character_leg_length(character: Character) -> float:
    """``leg_length`` of the character's rest pose."""
    x = character.forward_kinematics(character.model.qpos0[None])["xpos"][0]
    return float(np.mean([np.linalg.norm(x[character.body_id(f"{s}_knee")] - x[character.body_id(f"{s}_hip")])
                          + np.linalg.norm(x[character.body_id(f"{s}_ankle")] - x[character.body_id(f"{s}_knee")])
                          for s in ("left", "right")]))


def prepare(clip: Clip, units: str | float | None, up: str | None) -> Clip:
    """The source in metres and z-up (units and up axis guessed unless given)."""
    return clip.to_metres(units or "auto").to_up("z", from_up=up)
