"""The dribble task (MCP's "Dribble"): move a soccer ball to a target on the ground.

Scene (added to the humanoid's spec): a free ball, a hollow sphere (shell inertia) of
``ball_radius`` 0.11 m and ``ball_mass`` 0.45 kg (a size-5 football), with rolling friction
``rolling_friction`` (m), so that a kicked ball slows down as on grass (about 0.5 m/s^2 at
0.01 m) rather than rolling for ever. It collides with the floor and the character; it has no
ground sensor, so the ball on the floor is no fall.

At reset the ball rests on the ground at a distance drawn from ``ball_distance`` in a uniform
direction from the character (which faces +x at the origin), and the target (a point on the
ground, ``target`` (N, 2), world frame) at a distance from ``target_distance`` from the ball;
both [0, 10] m, the paper's. A ball drawn inside the character's footprint (nearer than the
reach of its geoms below the ball's top, ``TransferEnv.footprint``, plus the ball's radius:
0.40 m for the humanoid and the biped, 0.51 m for the T-Rex) is moved out to its edge, where
it touches no geom: drawn inside, the physics would fling it out.

Observations: ``state`` as on the imitation task and ``goal`` (N, 16) in the character's heading
frame (positions relative to the root's horizontal position, heights above the ground, yaw
removed; quaternions (w, x, y, z), w >= 0): x_tar (3, on the ground), x_b (3), q_b (4), v_b (3)
(m/s), w_b (3) (rad/s) the ball's position, rotation and velocities. The reward, in [0, 1], is
the paper's 0.1 r_cv + 0.1 r_cp + 0.3 r_bv + 0.5 r_bp (section D, ``delivery_terms``: r_cv =
exp(-1.5 min(0, u_b . v_com - 1)^2), r_cp = exp(-0.5 ||x_com - x_b||^2), r_bv = exp(-1 min(0,
u_tar . v_b - 1)^2), r_bp = exp(-0.5 ||x_b - x_tar||^2), all horizontal: the ball rolls on the
ground, and the centre of mass cannot come down to it). Start
states, termination (falls) and resets are ``TransferEnv``'s; the time limit is 30 s, to walk up
to 10 m to the ball and dribble it 10 m on.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .arrays import namespace, zeros
from .delivery_env import DeliveryConfig, DeliveryEnv
from .features import heading_frame

BALL = "dribble_ball"


@dataclass(frozen=True)
class DribbleConfig(DeliveryConfig):
    """``DeliveryConfig``'s fields (episode_seconds 30 s), and: ball_radius (m), ball_mass
    (kg), rolling_friction (m, MuJoCo's rolling coefficient); ball_distance, target_distance:
    ranges (m) of the character-to-ball and ball-to-target distances; weights and scales of
    (r_cv, r_cp, r_bv, r_bp), the paper's (section D, the dribble reward)."""

    ball_radius: float = 0.11
    ball_mass: float = 0.45
    rolling_friction: float = 0.01
    ball_distance: tuple[float, float] = (0.0, 10.0)  # section D: [0 m, 10 m] from the character
    target_distance: tuple[float, float] = (0.0, 10.0)  # section D: [0 m, 10 m] from the ball
    weights: tuple[float, float, float, float] = (0.1, 0.1, 0.3, 0.5)  # section D: (w_cv, w_cp, w_bv, w_bp)
    scales: tuple[float, float, float, float] = (1.5, 0.5, 1.0, 0.5)  # section D: r_cv, r_cp, r_bv, r_bp exponents


class DribbleEnv(DeliveryEnv):
    """``DeliveryEnv`` with a ball to dribble to ``target`` (N, 2) (humanoid, biped, T-Rex)."""

    Config = DribbleConfig
    torch_logic = True
    goal_size = 16
    _snapshot_fields = DeliveryEnv._snapshot_fields + ("target",)

    def __init__(self, character: str = "humanoid", num_envs: int = 16, seed: int | None = None,
                 config: DribbleConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        super().__init__(character, num_envs, seed, config, backend=backend, device=device)
        self.target = self._array(np.zeros((num_envs, 2)))
        self._ball = self._object = self.character.body_id(BALL)
        self._ball_qpos = int(self.model.jnt_qposadr[self.model.body_jntadr[self._ball]])
        self.clearance = self.footprint(2 * self.config.ball_radius) + self.config.ball_radius  # m

    def _scene(self, spec: mujoco.MjSpec) -> None:
        cfg = self.config
        ball = spec.worldbody.add_body(name=BALL)
        ball.add_freejoint(name=BALL)
        # contype/conaffinity 3: the ball meets the floor and the character (whose geoms, 2/1,
        # meet only what has bit 1 in conaffinity or bit 2 in contype); condim 6 for rolling friction.
        ball.add_geom(name=BALL, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[cfg.ball_radius, 0, 0], mass=cfg.ball_mass,
                      typeinertia=mujoco.mjtGeomInertia.mjINERTIA_SHELL, condim=6,
                      friction=[1.0, 0.005, cfg.rolling_friction], contype=3, conaffinity=3, rgba=[0.9, 0.9, 0.9, 1])

    def _reset_task(self, ids, qpos, qvel) -> None:
        cfg = self.config
        ball = self._clear_of_character(self._around(np.zeros((len(ids), 2)), cfg.ball_distance), self.clearance)
        target = self._around(ball, cfg.target_distance)
        self.target[ids] = self._array(target)
        b = self._ball_qpos
        qpos[:, b:b + 2] = ball
        qpos[:, b + 2] = cfg.ball_radius

    def _goal(self, ids, lin, ang) -> np.ndarray:
        root, yaw = self.root_frame(ids)
        b = self._ball
        xp = namespace(root)
        target = xp.concatenate([self.target[ids], zeros((len(root), 1), like=root)], axis=1)
        positions = xp.stack([target, self.sim.live("xpos")[ids, b]], axis=1)
        p, v, q = heading_frame(root, yaw, positions, xp.stack([lin[:, b], ang[:, b]], axis=1),
                                self.sim.live("xquat")[ids, b][:, None])
        return xp.concatenate([p[:, 0], p[:, 1], q[:, 0], v[:, 0], v[:, 1]], axis=1)

    def _delivery_target(self) -> np.ndarray:
        return self.target

