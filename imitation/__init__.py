"""imitation/: the environments (``imitation.envs``: physics, features, reference, rewards, the
task envs, the task registry, the Gymnasium wrappers) and learning (``imitation.learning``:
policies, PPO, normalisers, checkpoints, run logs, pre-training, evaluation, primitive sets,
transfer).

Importing it is light (no MuJoCo, no torch): it registers every task of the registry with
Gymnasium (``primo/Imitation-v0``, ``primo/Direction-v0``, ``primo/Heading-v0``,
``primo/Holdout-v0``, ``primo/Carry-v0``, ``primo/Dribble-v0``) by string entry point, and the
env classes and configs below are imported on first use (``from imitation import ImitationEnv``).
"""
from __future__ import annotations

import importlib

from .envs.vector_env import register

_LAZY = {
    "ImitationConfig": "imitation.envs.imitation_env", "ImitationEnv": "imitation.envs.imitation_env",
    "DirectionConfig": "imitation.envs.direction_env", "DirectionEnv": "imitation.envs.direction_env",
    "HOLDOUT": "imitation.envs.direction_env",
    "HeadingConfig": "imitation.envs.heading_env", "HeadingEnv": "imitation.envs.heading_env",
    "CarryConfig": "imitation.envs.carry_env", "CarryEnv": "imitation.envs.carry_env",
    "DribbleConfig": "imitation.envs.dribble_env", "DribbleEnv": "imitation.envs.dribble_env",
    "TransferConfig": "imitation.envs.transfer_env", "TransferEnv": "imitation.envs.transfer_env",
    "PDTargets": "imitation.envs.pd_targets", "RewardConfig": "imitation.envs.reward",
    "BatchVecEnv": "imitation.envs.vector_env", "TaskVecEnv": "imitation.envs.vector_env",
}

register()


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'imitation' has no attribute {name!r}")


__all__ = sorted(_LAZY) + ["register"]
