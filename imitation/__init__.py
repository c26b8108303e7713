"""imitation/: batched MuJoCo simulation, the imitation task and its Gymnasium vector envs.

Importing it registers ``primo/Imitation-v0`` with Gymnasium. MCP policies, PPO and the
transfer tasks are the next issues.
"""
from .imitation_env import ImitationConfig, ImitationEnv
from .reward import RewardConfig
from .vector_env import BatchVecEnv, ImitationVecEnv, register

register()

__all__ = ["ImitationConfig", "ImitationEnv", "ImitationVecEnv", "BatchVecEnv", "RewardConfig", "register"]
