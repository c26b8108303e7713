"""Stable-Baselines3's PPO on ``primo/Imitation-v0``.

SB3 has its own ``VecEnv`` interface; ``GymnasiumVecEnvForSB3`` below adapts any Gymnasium
vector env with SAME_STEP autoreset to it (no copies of the simulations: one batch steps them
all). Needs ``pip install stable-baselines3``.

    python examples/sb3_ppo.py --num-envs 16 --timesteps 20000
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.vec_env import VecEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import imitation  # noqa: E402,F401  (registers primo/Imitation-v0)


class GymnasiumVecEnvForSB3(VecEnv):
    """SB3's VecEnv over a Gymnasium VectorEnv whose finished sub-envs reset in the same step."""

    def __init__(self, env: gymnasium.vector.VectorEnv):
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions = None

    def reset(self):
        obs, _ = self.env.reset(seed=self._seeds[0] if any(s is not None for s in self._seeds) else None)
        self._reset_seeds()
        return obs

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), done, infos

    def close(self):
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))


def main(argv=None) -> PPO:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clips", nargs="+", default=sorted(str(c) for c in Path("data_fixtures/humanoid").glob("*.json")),
                   help="reference clips (default: the bundled humanoid corpus)")
    p.add_argument("--num-envs", type=int, default=16, help="parallel simulations")
    p.add_argument("--timesteps", type=int, default=20_000, help="environment steps to train for")
    p.add_argument("--seed", type=int, default=0, help="seed")
    args = p.parse_args(argv)
    envs = gymnasium.make_vec("primo/Imitation-v0", num_envs=args.num_envs, character="humanoid", clips=args.clips,
                              seed=args.seed)
    model = PPO("MultiInputPolicy", GymnasiumVecEnvForSB3(envs), n_steps=64, batch_size=256, gamma=0.95,
                seed=args.seed, verbose=1)
    # SB3's default logger makes an (empty) SB3-<date> folder in the temp dir on every run: print only.
    model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)]))
    model.learn(total_timesteps=args.timesteps)
    return model


if __name__ == "__main__":
    main()
