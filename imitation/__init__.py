"""imitation/: batched MuJoCo simulation, the imitation and direction tasks (Gymnasium vector
envs), the MCP and Scratch policies (``policies``), PPO pre-training (``ppo``) and primitive
sets (``primitive_set``).

Importing it registers ``primo/Imitation-v0`` and ``primo/Direction-v0`` with Gymnasium. The
transfer tasks are the next issue.
"""
from .direction_env import DirectionConfig, DirectionEnv
from .imitation_env import ImitationConfig, ImitationEnv
from .reward import RewardConfig
from .vector_env import BatchVecEnv, DirectionVecEnv, ImitationVecEnv, register

register()

__all__ = ["DirectionConfig", "DirectionEnv", "DirectionVecEnv", "ImitationConfig", "ImitationEnv",
           "ImitationVecEnv", "BatchVecEnv", "RewardConfig", "register"]
