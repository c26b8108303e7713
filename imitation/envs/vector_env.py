"""Gymnasium vector environments over the batch tasks, one per task of the registry
(``tasks.TASKS``, its ``gym_id``): ``primo/Imitation-v0``, ``primo/Direction-v0`` and the
transfer tasks ``primo/Heading-v0``, ``primo/Holdout-v0``, ``primo/Carry-v0``,
``primo/Dribble-v0``.

    env = gymnasium.make_vec("primo/Imitation-v0", num_envs=64, character="humanoid",
                             clips=["walk.json", ...], seed=0)

Keywords: ``character`` (default: the task's first), ``clips`` (tasks that imitate), ``seed``,
``config`` (the task's config dataclass), ``backend`` (the physics, default "native"), and any
field of the task's config as a keyword of its own. Observations are a Dict of ``state`` (N, S)
and ``goal`` (N, G), float32; actions (N, nu) in [-1, 1] (PD targets around the default pose,
scaled to each joint's range). Finished environments reset in the same step
(``autoreset_mode`` SAME_STEP): their last observation is in ``info["final_obs"]`` where
``info["_final_obs"]`` is set. Reward terms are in ``info`` too.

``register`` registers every task's id with Gymnasium by string entry point: it imports neither
MuJoCo nor torch (``import imitation`` calls it).
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import tasks


def configured(env_id: str, default, config, overrides: dict):
    """``config`` (or ``default``) with keyword ``overrides`` of its dataclass's fields; an
    unknown keyword is a TypeError naming it and ``env_id``."""
    cfg = config or default
    if not overrides:
        return cfg
    unknown = [k for k in overrides if k not in type(cfg).__dataclass_fields__]
    if unknown:
        raise TypeError(f"unknown option {unknown[0]!r} for {env_id}")
    return type(cfg)(**{**cfg.__dict__, **overrides})


class BatchVecEnv(VectorEnv):
    """A Gymnasium ``VectorEnv`` over one of primo's batch environments (``ImitationEnv``,
    ``DirectionEnv``, a transfer task's): the batch env steps all N simulations in one call;
    this adds spaces, float32 observations and Gymnasium's info conventions. Over an env with
    ``torch_arrays`` (every task on the warp backend) observations, rewards and flags are
    torch tensors on its device (float32 observations) and actions may be; numpy otherwise."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, env):
        self.env = env
        self.num_envs = env.num_envs
        box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float32)  # noqa: E731
        self.single_observation_space = spaces.Dict({"state": box(env.state_size), "goal": box(env.goal_size)})
        self.single_action_space = spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.control_hz = env.sim.control_hz
        self.physics_hz = env.sim.physics_hz

    def _obs(self, state: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        if self.env.torch_arrays:
            return {"state": state.float(), "goal": goal.float()}
        return {"state": state.astype(np.float32), "goal": goal.astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        state, goal = self.env.reset(seed=seed)
        return self._obs(state, goal), {}

    def step(self, actions):
        state, goal, reward, terminated, truncated, raw = self.env.step(actions)
        info: dict = {k: v for k, v in raw.items() if tuple(getattr(v, "shape", ())) == (self.num_envs,)}
        if "done" in raw:
            final = np.full(self.num_envs, None, dtype=object)
            for row, i in enumerate(self.env._host(raw["done"])):
                final[i] = self._obs(raw["final_state"][row], raw["final_goal"][row])
            info["final_obs"] = final
            info["_final_obs"] = terminated | truncated
        if raw["errors"]:
            errors = np.full(self.num_envs, "", dtype=object)
            for i, message in raw["errors"].items():
                errors[i] = message
            info["error"], info["_error"] = errors, errors != ""
        return self._obs(state, goal), reward, terminated, truncated, info


class TaskVecEnv(BatchVecEnv):
    """The Gymnasium ``VectorEnv`` of registered task ``task`` (see the module's docstring)."""

    def __init__(self, task: str, num_envs: int = 16, character: str | None = None, clips=None,
                 seed: int | None = None, config=None, backend: str = "native", device: str = "cpu",
                 **overrides):
        entry = tasks.get(task)
        cfg = configured(entry.gym_id, entry.default_config(), config, overrides)
        super().__init__(entry.make(character or entry.characters[0], num_envs, seed, clips=clips, config=cfg,
                                    backend=backend, device=device))


def register() -> None:
    """Register every task of the registry with Gymnasium (done on ``import imitation``)."""
    for task in tasks.TASKS.values():
        if task.gym_id not in gymnasium.registry:
            gymnasium.register(id=task.gym_id, vector_entry_point="imitation.envs.vector_env:TaskVecEnv",
                               kwargs={"task": task.name})
