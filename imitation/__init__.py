"""imitation/: batched MuJoCo simulation, the imitation task and its Gymnasium vector envs.

Importing it registers ``primo/Imitation-v0`` and ``primo/Direction-v0`` with Gymnasium. MCP
policies, PPO and the transfer tasks are the next issues.
"""
from .direction_env import DirectionConfig, DirectionEnv
from .imitation_env import ImitationConfig, ImitationEnv
from .reward import RewardConfig
from .vector_env import BatchVecEnv, DirectionVecEnv, ImitationVecEnv, register

register()

__all__ = ["DirectionConfig", "DirectionEnv", "DirectionVecEnv", "ImitationConfig", "ImitationEnv",
           "ImitationVecEnv", "BatchVecEnv", "RewardConfig", "register"]
