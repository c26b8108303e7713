"""What the tasks that move an object to a target share (carry: a box onto a table; dribble: a
ball to a point on the ground): ``DeliveryEnv``, a ``TransferEnv`` whose reward is the paper's
weighted sum of ``delivery_terms`` (the centre of mass to the object and near it, the object to
the target and at it).

A delivery task adds its object to the scene and names it (``_object``, a body id), and says
where the object must go (``_delivery_target``, (N, K) world frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import namespace
from .transfer_env import TransferConfig, TransferEnv

TERMS = ("r_cv", "r_cp", "r_bv", "r_bp")


@dataclass(frozen=True)
class DeliveryConfig(TransferConfig):
    """``TransferConfig``'s fields (episode_seconds 30 s: to walk up to 10 m to the object and
    10 m on with it), and: target_speed (m/s, the paper's v^ = 1) and near (m) of
    ``delivery_terms``; weights of (r_cv, r_cp, r_bv, r_bp); scales: their exponents' constants
    (m^-2 or (m/s)^-2). Each task sets weights and scales to the paper's (section D).

    ``near`` 0 is the paper's form of r_cv and r_bv. Above 0 it is our option (off by default):
    within ``near`` of the object (target) r_cv (r_bv) is 1, since there is no farther to go;
    in the paper's form a character standing still on the target with the ball earns r_bv =
    exp(-1) and is paid to push it on (the README measures what the option changes)."""

    episode_seconds: float = 30.0
    target_speed: float = 1.0
    near: float = 0.0
    weights: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)
    scales: tuple[float, float, float, float] = (1.5, 0.5, 1.0, 0.5)


class DeliveryEnv(TransferEnv):
    """``TransferEnv`` rewarded for moving body ``_object`` to ``_delivery_target()``.
    Diagnostic ``progress`` (N,) m: how much nearer the object is to the target, horizontally,
    than at the episode's start (above 0: it was moved towards the target)."""

    Config = DeliveryConfig
    diagnostics = ("progress",)
    _object: int  # body id of the object, set by the task's constructor
    _snapshot_fields = TransferEnv._snapshot_fields + ("_start_distance",)

    def __init__(self, character: str = "humanoid", num_envs: int = 16, seed: int | None = None,
                 config: DeliveryConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        super().__init__(character, num_envs, seed, config, backend=backend, device=device)
        self._object_before = self._array(np.zeros((num_envs, 2)))
        self._start_distance = self._array(np.zeros(num_envs))

    def _delivery_target(self) -> np.ndarray:
        """(N, K) where each object must go, world frame (K = 3 a point, 2 a point on the ground)."""
        raise NotImplementedError

    def _object_distance(self, ids=slice(None)) -> np.ndarray:
        """(k,) horizontal distance (m) from each object to its target."""
        offset = self._delivery_target()[ids, :2] - self.sim.live("xpos")[ids, self._object, :2]
        return namespace(offset).sqrt((offset * offset).sum(axis=1))  # np.linalg.norm's own sum

    def _reset_envs(self, ids: np.ndarray) -> None:
        super()._reset_envs(ids)
        self._start_distance[ids] = self._object_distance(ids)

    def _before_step(self) -> None:
        self._object_before[:] = self.sim.live("xpos")[:, self._object, :2]

    def _reward_terms(self, com_velocity: np.ndarray) -> dict[str, np.ndarray]:
        cfg = self.config
        obj = self.sim.live("xpos")[:, self._object]
        terms = delivery_terms(self.com(), com_velocity, obj, (obj[:, :2] - self._object_before) / self.sim.dt,
                               self._delivery_target(), cfg.target_speed, cfg.near, cfg.scales)
        terms["reward"] = sum(w * terms[k] for w, k in zip(cfg.weights, TERMS))
        terms["progress"] = self._start_distance - self._object_distance()
        return terms


def delivery_terms(com: np.ndarray, com_velocity: np.ndarray, obj: np.ndarray, obj_velocity: np.ndarray,
                   target: np.ndarray, target_speed: float, near: float,
                   scales: tuple[float, float, float, float]) -> dict[str, np.ndarray]:
    """The MCP terms of moving an object (the carry task's box, the dribble task's ball) to a
    target, each (N,) in [0, 1]; ``scales`` (c_cv, c_cp, c_bv, c_bp):

        r_cv = exp(-c_cv max(0, v^ - u_o . v_com)^2)  the character goes to the object at v^
        r_cp = exp(-c_cp ||x_o - x_com||^2)           and is near it
        r_bv = exp(-c_bv max(0, v^ - u_t . v_o)^2)    the object goes to the target at v^
        r_bp = exp(-c_bp ||x_t - x_o||^2)             and is at it

    com (N, 3) and com_velocity (N, 2) the character's centre of mass; obj (N, 3) and
    obj_velocity (N, 2) the object's position and horizontal velocity; target (N, K): where the
    object must go, compared with obj[:, :K] in r_bp (K = 3 for a box on a table, 2 for a ball
    on the ground). u_o, u_t: horizontal unit directions from the centre of mass to the object
    and from the object to the target; metres, m/s. With ``near`` > 0 (m, horizontally; 0 is
    the paper's form) r_cv (r_bv) is 1 within ``near`` of the object (target): there is no
    farther to go (a character standing on the target with the ball would otherwise be paid to
    push it away). numpy or torch (``arrays``)."""
    c_cv, c_cp, c_bv, c_bp = scales
    xp = namespace(obj)

    def towards(offset: np.ndarray, velocity: np.ndarray, scale: float) -> np.ndarray:
        distance = xp.sqrt((offset * offset).sum(axis=1))  # np.linalg.norm's own sum
        speed = (offset * velocity).sum(axis=1) / distance.clip(min=1e-9)
        return xp.where(distance < near, 1.0, xp.exp(-scale * (target_speed - speed).clip(min=0.0) ** 2))

    to_obj = obj[:, :2] - com[:, :2]
    to_target = target[:, :2] - obj[:, :2]
    K = target.shape[1]
    return {"r_cv": towards(to_obj, com_velocity, c_cv),
            "r_cp": xp.exp(-c_cp * (to_obj ** 2).sum(axis=1)),
            "r_bv": towards(to_target, obj_velocity, c_bv),
            "r_bp": xp.exp(-c_bp * ((target - obj[:, :K]) ** 2).sum(axis=1))}
