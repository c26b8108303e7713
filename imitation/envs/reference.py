"""The reference motions of an imitation task: a corpus of character motions with their
kinematics precomputed once at the control rate, stacked for vectorised lookup.

Every clip's frames are one control step apart. A reference frame is addressed by (clip, frame)
or by its row in the stacked arrays, ``start[clip] + frame``; ``aligned`` places rows in an
environment's world with a yaw and a horizontal offset (a reference switched mid-episode
continues from where the previous one was).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch

from motion.characters import Character, CharacterMotion

from .arrays import copy
from .features import yaw_multiply, yaw_rotate
from .reward import local_rotations, relative_to_root
from .physics import spatial_to_body_velocity

MIN_FRAMES = 4  # three control steps: a start, a step, and the step's two-frame goal


@dataclass
class Reference:
    """Stacked reference kinematics, R rows over all clips; bodies exclude the world.

    qpos (R, nq), qvel (R, nv); xquat (R, B, 4); vectors (R, 3 B + 1, 3): xpos, linvel and
    angvel of the B bodies and the world centre of mass, side by side so that one gather and
    one rotation align them all (``xpos``, ``linvel``, ``angvel``, ``com`` are views); for the
    reward, which alignment does not change, local (R, B, 4) rotations in the parents' frames and
    ends (R, E, 3) the end effectors relative to the root in its heading frame;
    start (C,), length (C,) rows of each clip; names (C,); loop (C,) whether a clip is cyclic
    (its last frame is its first, moved on by one cycle).
    """

    names: list[str]
    start: np.ndarray
    length: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    xquat: np.ndarray
    vectors: np.ndarray
    local: np.ndarray
    ends: np.ndarray
    loop: np.ndarray

    def on_device(self, device) -> "Reference":
        """The arrays the env logic reads as torch tensors on ``device`` (names stay a list)."""
        import torch
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return Reference(**{k: v if k == "names" else torch.as_tensor(v, device=device) for k, v in fields.items()})

    @property
    def num_clips(self) -> int:
        return len(self.names)

    @property
    def num_bodies(self) -> int:
        return self.xquat.shape[1]

    @property
    def xpos(self) -> np.ndarray:
        return self.vectors[:, :self.num_bodies]

    @property
    def linvel(self) -> np.ndarray:
        return self.vectors[:, self.num_bodies:2 * self.num_bodies]

    @property
    def angvel(self) -> np.ndarray:
        return self.vectors[:, 2 * self.num_bodies:3 * self.num_bodies]

    @property
    def com(self) -> np.ndarray:
        return self.vectors[:, 3 * self.num_bodies]


def build_reference(character: Character, motions: list[CharacterMotion], control_hz: float) -> Reference:
    """Precompute the kinematics of ``motions`` on ``character`` (its env model) with one
    batched forward pass. Raises ValueError naming the clip that does not fit."""
    if not motions:
        raise ValueError("the reference corpus is empty: give at least one clip")
    for m in motions:
        try:
            m.check_for(character)
        except ValueError as e:
            raise ValueError(f"clip {m.source!r}: {e}") from None
        if abs(m.fps - control_hz) > 1e-6:
            raise ValueError(f"clip {m.source!r} is at {m.fps:g} fps; the task runs at {control_hz:g} Hz: "
                             f"retarget it with --fps {control_hz:g}")
        if m.num_frames < MIN_FRAMES:
            raise ValueError(f"clip {m.source!r} has {m.num_frames} frames; a reference needs at least {MIN_FRAMES} "
                             "control steps")
        if not (np.isfinite(m.qpos).all() and np.isfinite(m.qvel).all()):
            raise ValueError(f"clip {m.source!r} holds non-finite coordinates")
    qpos = np.concatenate([m.qpos for m in motions])
    qvel = np.concatenate([m.qvel for m in motions])
    model = character.model
    sims = batch.Batch(model, nsim=len(qpos), nthread=0)
    out = {k: sims.bind(k) for k in ("xpos", "xquat", "cvel", "subtree_com")}
    sims.bind("qpos")[:] = qpos
    sims.bind("qvel")[:] = qvel
    sims.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
    xpos, xquat = np.array(out["xpos"]), np.array(out["xquat"])
    lin, ang = spatial_to_body_velocity(np.array(out["cvel"]), xpos, np.array(out["subtree_com"]), model.body_rootid)
    lengths = np.array([m.num_frames for m in motions])
    com = np.array(out["subtree_com"])[:, 1:2]
    vectors = np.concatenate([xpos[:, 1:], lin[:, 1:], ang[:, 1:], com], axis=1)
    parents = model.body_parentid[1:] - 1
    ends = np.array([character.body_id(n) - 1 for n in character.end_effectors])
    return Reference(names=[m.source for m in motions], start=np.concatenate([[0], np.cumsum(lengths)[:-1]]),
                     length=lengths, qpos=qpos, qvel=qvel, xquat=xquat[:, 1:], vectors=vectors,
                     local=local_rotations(xquat[:, 1:], parents),
                     ends=relative_to_root(xpos[:, 1:], xquat[:, 1], ends),
                     loop=np.array([bool(m.loop) for m in motions]))


def sample_starts(ref: Reference, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(clips (n,), frames (n,)) of reference state initialisation: clips uniformly, then start
    frames uniformly among those with a step and its two-frame goal after them (0 .. length - 4)."""
    clips = rng.integers(0, ref.num_clips, size=n)
    frames = (rng.random(n) * (ref.length[clips] - 3)).astype(np.int64)
    return clips, frames


def aligned(ref: Reference, rows: np.ndarray, yaw: np.ndarray, offset: np.ndarray) -> dict[str, np.ndarray]:
    """Reference rows (N,) placed in environment worlds: turned by ``yaw`` (N,) about +z and
    shifted horizontally by ``offset`` (N, 2). Returns xpos, xquat, linvel, angvel, com and
    ``vectors`` (xpos, linvel, angvel side by side), views of one array."""
    B = ref.num_bodies
    v = yaw_rotate(yaw, ref.vectors[rows])
    v[:, :B, :2] += offset[:, None]
    v[:, 3 * B, :2] += offset
    return {"xpos": v[:, :B], "xquat": yaw_multiply(yaw, ref.xquat[rows]), "linvel": v[:, B:2 * B],
            "angvel": v[:, 2 * B:3 * B], "com": v[:, 3 * B], "vectors": v[:, :3 * B]}


def aligned_root(ref: Reference, rows: np.ndarray, yaw: np.ndarray, offset: np.ndarray) -> dict[str, np.ndarray]:
    """What the reward needs of reference rows (N,) placed as by ``aligned``: ``root`` (N, 4)
    the root body's world rotation and ``com`` (N, 3) the centre of mass."""
    com = yaw_rotate(yaw, ref.com[rows])
    com[:, :2] += offset
    return {"root": yaw_multiply(yaw, ref.xquat[rows, :1])[:, 0], "com": com}


def aligned_state(ref: Reference, rows: np.ndarray, yaw: np.ndarray, offset: np.ndarray,
                  free_qpos: int, free_qvel: int) -> tuple[np.ndarray, np.ndarray]:
    """qpos (N, nq) and qvel (N, nv) of reference rows in environment worlds: the free joint
    (at qpos/qvel addresses ``free_qpos``/``free_qvel``) is turned and shifted, hinges copied.
    numpy or torch (``arrays``)."""
    qpos, qvel = copy(ref.qpos[rows]), copy(ref.qvel[rows])
    a, d = free_qpos, free_qvel
    position = yaw_rotate(yaw, qpos[:, a:a + 3])
    position[:, :2] += offset
    qpos[:, a:a + 3] = position
    qpos[:, a + 3:a + 7] = yaw_multiply(yaw, qpos[:, None, a + 3:a + 7])[:, 0]
    qvel[:, d:d + 3] = yaw_rotate(yaw, qvel[:, d:d + 3])  # world linear velocity; angular is local
    return qpos, qvel


def load_motions(character: Character, clips: list, control_hz: float) -> list[CharacterMotion]:
    """Character motions for the corpus: CharacterMotion objects as they are, files through
    ``retarget.motion_from_file`` (character-motion .npz as they are, anything else retargeted at
    the control rate)."""
    import retarget

    return [c if isinstance(c, CharacterMotion) else retarget.motion_from_file(c, character, fps=control_hz)
            for c in clips]
