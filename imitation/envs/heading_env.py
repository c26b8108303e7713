"""The heading task (MCP's "Heading"): run at 1 m/s in a target direction that keeps turning.

Each environment's target heading theta (rad, world frame, counterclockwise from +x, kept
unwrapped) is drawn uniformly from [0, 2 pi) at reset, relative to the start heading (every
episode starts facing +x: the features are yaw-invariant, so the start yaw adds nothing), and
after every control step changes by U(-``max_turn``, ``max_turn``). Observations: ``state``
(N, 1 + 13 B) as on the imitation task and ``goal`` (N, 2) the target direction in the
character's heading frame as the paper writes it, (cos(theta - yaw), -sin(theta - yaw)), yaw
the root's heading. The reward (in [0, 1]) is the paper's

    r = exp(-speed_weight * (u . v_com - target_speed)^2)

with u = (cos theta, sin theta) and v_com the character's horizontal centre-of-mass velocity
over the step (displacement / dt, as ``DirectionEnv``), theta the heading the policy saw.
Start states, termination and resets are ``TransferEnv``'s (a fall: any body but the feet on
the ground). Defined for the humanoid, the biped and the T-Rex. The paper (section D): Delta theta ~
U(-0.15, 0.15) rad a step, r = exp(-4 (u . v_com - 1)^2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arrays import namespace
from .transfer_env import TransferConfig, TransferEnv


@dataclass(frozen=True)
class HeadingConfig(TransferConfig):
    """``TransferConfig``'s fields (episode_seconds 20 s), and: target_speed (m/s) along the
    heading; max_turn: the largest change of the heading per control step (rad);
    speed_weight: the reward's scale on the squared speed error ((m/s)^-2)."""

    target_speed: float = 1.0  # section D: v^ = 1 m/s
    max_turn: float = 0.15  # section D: Delta theta ~ U(-0.15, 0.15) rad per step
    speed_weight: float = 4.0  # section D: exp(-4 (u . v_com - v^)^2)


def heading_reward(speed_along: np.ndarray, target_speed: float, speed_weight: float) -> np.ndarray:
    """exp(-speed_weight * (speed_along - target_speed)^2): 1 at the target speed along the
    heading, (...) from ``speed_along`` (...) m/s (numpy or torch)."""
    return namespace(speed_along).exp(-speed_weight * (speed_along - target_speed) ** 2)


class HeadingEnv(TransferEnv):
    """``TransferEnv`` with a turning target heading: ``theta`` (N,) rad, world frame."""

    Config = HeadingConfig
    torch_logic = True
    goal_size = 2
    diagnostics = ("speed_along",)  # m/s of the centre of mass along the target heading
    _snapshot_fields = TransferEnv._snapshot_fields + ("theta",)

    def __init__(self, character: str = "humanoid", num_envs: int = 16, seed: int | None = None,
                 config: HeadingConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        super().__init__(character, num_envs, seed, config, backend=backend, device=device)
        self.theta = self._array(np.zeros(num_envs))

    def _reset_task(self, ids, qpos, qvel) -> None:
        self.theta[ids] = self._array(self.rng.uniform(0.0, 2.0 * math.pi, size=len(ids)))

    def _goal(self, ids, lin, ang) -> np.ndarray:
        relative = self.theta[ids] - self.root_frame(ids)[1]
        xp = namespace(relative)
        return xp.stack([xp.cos(relative), -xp.sin(relative)], axis=1)

    def _reward_terms(self, com_velocity: np.ndarray) -> dict[str, np.ndarray]:
        cfg = self.config
        xp = namespace(self.theta)
        along = com_velocity[:, 0] * xp.cos(self.theta) + com_velocity[:, 1] * xp.sin(self.theta)
        return {"reward": heading_reward(along, cfg.target_speed, cfg.speed_weight), "speed_along": along}

    def _after_step(self) -> None:
        m = self.config.max_turn
        self.theta += self._array(self.rng.uniform(-m, m, size=self.num_envs))

