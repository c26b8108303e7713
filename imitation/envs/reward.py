"""DeepMimic's imitation reward, vectorised over environments; each term is kept on its own.

r = w_pose r_pose + w_vel r_vel + w_end r_end + w_com r_com with
r_pose = exp(-k_pose sum_j angle(q^_j (-) q_j)^2) over the root's world rotation and every
joint's local rotation; r_vel = exp(-k_vel ||dq^ - dq||^2) over the root's angular velocity and
the hinge rates; r_end = exp(-k_end sum_e ||p^_e - p_e||^2) over end effectors relative to the
root, in the root's heading frame; r_com = exp(-k_com ||p^_com - p_com||^2), world.
Written once against the array namespace (``arrays``): numpy arrays or torch tensors alike.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion import quaternion as quat

from .arrays import namespace
from .features import heading, yaw_rotate


@dataclass(frozen=True)
class RewardConfig:
    w_pose: float = 0.65
    w_vel: float = 0.1
    w_end: float = 0.15
    w_com: float = 0.1
    k_pose: float = 2.0
    k_vel: float = 0.1
    k_end: float = 40.0
    k_com: float = 10.0


def local_rotations(xquat: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(N, B, 4) each body's rotation in its parent's frame (the root's in the world), from
    world rotations (N, B, 4); ``parents`` (B,) index into the same bodies, -1 for the root."""
    parent = xquat[:, np.maximum(parents, 0)]
    # conj(parent) * q, the root's own world rotation (its product with the identity, exactly)
    local = namespace(xquat).stack(quat.multiply_components(
        (parent[..., 0], -parent[..., 1], -parent[..., 2], -parent[..., 3]),
        (xquat[..., 0], xquat[..., 1], xquat[..., 2], xquat[..., 3])), axis=-1)
    root = parents < 0
    local[:, root] = xquat[:, root]
    return local


def relative_to_root(xpos: np.ndarray, root_quat: np.ndarray, bodies: np.ndarray) -> np.ndarray:
    """(N, E, 3) positions of ``bodies`` relative to the root (body 0), in its heading frame."""
    return yaw_rotate(-heading(root_quat), xpos[:, bodies] - xpos[:, :1])


def imitation_reward(cfg: RewardConfig, sim: dict[str, np.ndarray], ref: dict[str, np.ndarray],
                     parents: np.ndarray, end_effectors: np.ndarray, vel_dofs: np.ndarray) -> dict[str, np.ndarray]:
    """Reward (N,) and its terms for simulated bodies ``sim`` (xpos, xquat (N, B, ...), com
    (N, 3), qvel (N, nv)) against the reference ``ref``: its ``local`` rotations (N, B, 4) (the
    root's in the world), ``ends`` (N, E, 3) end effectors relative to its root in its heading
    frame, com and qvel (both frame-free but the root's, precomputed per reference frame).
    Returns "reward", "pose", "vel", "end", "com"."""
    # The angle of the difference conj(q) q^ of unit quaternions from their 4D dot product (the
    # difference's w), without forming it: 2 atan2(sqrt(1 - d^2), |d|).
    xp = namespace(sim["xquat"])
    d = xp.abs(xp.einsum("nbi,nbi->nb", local_rotations(sim["xquat"], parents), ref["local"]))
    pose_err = xp.sum((2.0 * xp.arctan2(xp.sqrt((1.0 - d * d).clip(min=0.0)), d)) ** 2, axis=1)
    vel_err = xp.sum((ref["qvel"][:, vel_dofs] - sim["qvel"][:, vel_dofs]) ** 2, axis=1)
    ends = relative_to_root(sim["xpos"], sim["xquat"][:, 0], end_effectors)
    end_err = xp.sum(xp.sum((ref["ends"] - ends) ** 2, axis=-1), axis=1)
    com_err = xp.sum((ref["com"] - sim["com"]) ** 2, axis=1)
    terms = {"pose": xp.exp(-cfg.k_pose * pose_err), "vel": xp.exp(-cfg.k_vel * vel_err),
             "end": xp.exp(-cfg.k_end * end_err), "com": xp.exp(-cfg.k_com * com_err)}
    terms["reward"] = (cfg.w_pose * terms["pose"] + cfg.w_vel * terms["vel"] + cfg.w_end * terms["end"]
                       + cfg.w_com * terms["com"])
    return terms
