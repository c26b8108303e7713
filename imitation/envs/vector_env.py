"""Gymnasium vector environments over the batch tasks: ``primo/Imitation-v0``, ``primo/Direction-v0``
and the transfer tasks ``primo/Heading-v0``, ``primo/Holdout-v0``, ``primo/Carry-v0``,
``primo/Dribble-v0``.

    env = gymnasium.make_vec("primo/Imitation-v0", num_envs=64, character="humanoid",
                             clips=["walk.json", ...], seed=0)

Observations are a Dict of ``state`` (N, S) and ``goal`` (N, G), float32; actions (N, nu) in
[-1, 1] (PD targets around the default pose, scaled to each joint's range). Finished
environments reset in the same step (``autoreset_mode`` SAME_STEP): their last observation is
in ``info["final_obs"]`` where ``info["_final_obs"]`` is set. Reward terms are in ``info`` too.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .carry_env import CarryConfig, CarryEnv
from .direction_env import HOLDOUT, DirectionConfig, DirectionEnv
from .dribble_env import DribbleConfig, DribbleEnv
from .heading_env import HeadingConfig, HeadingEnv
from .imitation_env import ImitationConfig, ImitationEnv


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
    this adds spaces, float32 observations and Gymnasium's info conventions."""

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

    @staticmethod
    def _obs(state: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        return {"state": state.astype(np.float32), "goal": goal.astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        state, goal = self.env.reset(seed=seed)
        return self._obs(state, goal), {}

    def step(self, actions):
        state, goal, reward, terminated, truncated, raw = self.env.step(actions)
        info: dict = {k: v for k, v in raw.items() if isinstance(v, np.ndarray) and v.shape == (self.num_envs,)}
        if "done" in raw:
            final = np.full(self.num_envs, None, dtype=object)
            for row, i in enumerate(raw["done"]):
                final[i] = self._obs(raw["final_state"][row], raw["final_goal"][row])
            info["final_obs"] = final
            info["_final_obs"] = terminated | truncated
        if raw["errors"]:
            errors = np.full(self.num_envs, "", dtype=object)
            for i, message in raw["errors"].items():
                errors[i] = message
            info["error"], info["_error"] = errors, errors != ""
        return self._obs(state, goal), reward, terminated, truncated, info


class ImitationVecEnv(BatchVecEnv):
    """``primo/Imitation-v0``: the imitation task (see ``imitation.imitation_env``)."""

    def __init__(self, num_envs: int = 16, character: str = "humanoid", clips=None, seed: int | None = None,
                 config: ImitationConfig | None = None, **overrides):
        if not clips:
            raise ValueError("primo/Imitation-v0 needs clips=[...]: files or CharacterMotions")
        cfg = configured("primo/Imitation-v0", ImitationConfig(), config, overrides)
        super().__init__(ImitationEnv(character, list(clips), num_envs=num_envs, seed=seed, config=cfg))


class DirectionVecEnv(BatchVecEnv):
    """``primo/Direction-v0``: the Ant runs in a direction (see ``imitation.direction_env``).
    Keyword options beyond ``config`` override ``DirectionConfig``'s fields."""

    def __init__(self, num_envs: int = 16, seed: int | None = None, config: DirectionConfig | None = None,
                 **overrides):
        cfg = configured("primo/Direction-v0", DirectionConfig(), config, overrides)
        super().__init__(DirectionEnv(num_envs=num_envs, seed=seed, config=cfg))


class HoldoutVecEnv(BatchVecEnv):
    """``primo/Holdout-v0``: the direction task over the held-out directions (``HOLDOUT``).
    Keyword options beyond ``config`` override its fields."""

    def __init__(self, num_envs: int = 16, seed: int | None = None, config: DirectionConfig | None = None,
                 **overrides):
        cfg = configured("primo/Holdout-v0", HOLDOUT, config, overrides)
        super().__init__(DirectionEnv(num_envs=num_envs, seed=seed, config=cfg))


class HeadingVecEnv(BatchVecEnv):
    """``primo/Heading-v0``: run in a turning target heading (see ``imitation.heading_env``).
    Keyword options beyond ``config`` override ``HeadingConfig``'s fields."""

    def __init__(self, num_envs: int = 16, character: str = "humanoid", seed: int | None = None,
                 config: HeadingConfig | None = None, **overrides):
        cfg = configured("primo/Heading-v0", HeadingConfig(), config, overrides)
        super().__init__(HeadingEnv(character, num_envs=num_envs, seed=seed, config=cfg))


class CarryVecEnv(BatchVecEnv):
    """``primo/Carry-v0``: the humanoid carries a box between tables (see
    ``imitation.carry_env``). Keyword options beyond ``config`` override ``CarryConfig``'s fields."""

    def __init__(self, num_envs: int = 16, seed: int | None = None, config: CarryConfig | None = None, **overrides):
        cfg = configured("primo/Carry-v0", CarryConfig(), config, overrides)
        super().__init__(CarryEnv("humanoid", num_envs=num_envs, seed=seed, config=cfg))


class DribbleVecEnv(BatchVecEnv):
    """``primo/Dribble-v0``: the humanoid dribbles a ball to a target (see
    ``imitation.dribble_env``). Keyword options beyond ``config`` override ``DribbleConfig``'s
    fields."""

    def __init__(self, num_envs: int = 16, seed: int | None = None, config: DribbleConfig | None = None, **overrides):
        cfg = configured("primo/Dribble-v0", DribbleConfig(), config, overrides)
        super().__init__(DribbleEnv("humanoid", num_envs=num_envs, seed=seed, config=cfg))


def register() -> None:
    """Register primo's environments with Gymnasium (done on ``import imitation``)."""
    if "primo/Imitation-v0" not in gymnasium.registry:
        gymnasium.register(id="primo/Imitation-v0", vector_entry_point="imitation.vector_env:ImitationVecEnv")
    if "primo/Direction-v0" not in gymnasium.registry:
        gymnasium.register(id="primo/Direction-v0", vector_entry_point="imitation.vector_env:DirectionVecEnv")
    for name in ("Holdout", "Heading", "Carry", "Dribble"):
        if f"primo/{name}-v0" not in gymnasium.registry:
            gymnasium.register(id=f"primo/{name}-v0", vector_entry_point=f"imitation.vector_env:{name}VecEnv")
