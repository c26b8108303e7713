"""The Ant's pre-training task on N batched simulations: run in a direction theta.

Each environment draws theta uniformly from ``theta_range`` at reset ([0, 3 pi / 2] for
pre-training; the transfer tasks pass the held-out [3 pi / 2, 2 pi]) and is rewarded as Gym's
Ant-v3 is for running along +x, with +x replaced by (cos theta, sin theta):

    r = 1.0 forward + 1.0 healthy - 0.5 ctrl_cost - 0.0005 contact_cost

forward: the whole-body centre of mass's horizontal velocity over the control step (its
displacement / dt) projected on the direction; healthy: 1 while the torso's height is within
``healthy_z`` and the state is finite; ctrl_cost: sum of the squared actions (clipped to
[-1, 1]); contact_cost: sum over bodies of the squared external contact wrenches
(``cfrc_ext``, clipped to ``contact_force_clip`` as Ant-v3 does). MuJoCo computes ``cfrc_ext``
only when a sensor needs it, so an accelerometer is added on a site at the torso.

For reports on the scale of the transfer tasks (mean reward per step in [0, 1]), info also
holds ``normalized_reward``: clip(reward / (forward_weight * normal_speed + healthy_weight), 0,
1), the reward as a fraction of that of a healthy ant running at ``normal_speed`` (1 m/s) along
theta at no cost; the training reward stays Ant-v3's.

Observations: ``state`` (N, 1 + 13 B) the Ant's ``state_features`` and ``goal`` (N, 2) the
direction in the torso's heading frame, (cos(theta - yaw), sin(theta - yaw)). Actions (N, 8)
in [-1, 1] are PD targets: the neutral pose plus action * ``action_scale`` * half of each
joint's range. The neutral pose is, by default, the middle of each joint's range ("middle"),
so that actions in [-1, 1] reach the whole range; "stand" uses the model's "stand" key, whose
ankles lie at the edge of their range (half of each ankle's actions are then clamped away).
Episodes start in the neutral pose, placed on the ground, with Ant-v3's reset noise (uniform
+-``reset_noise`` on the free joint's position and quaternion and on the hinges, which are
kept within their ranges; normal noise of scale ``reset_noise`` on the velocities), and the
ant facing +x (the goal is relative to the heading, so a random start heading would give away
the held-out directions). An episode ends (terminated) when the ant is unhealthy, when MuJoCo
fails in that simulation or on a non-finite action, and is truncated at the time limit;
finished environments reset inside the same step, as in ``ImitationEnv``.

Registered tasks: "direction" (the Ant's pre-training, theta in [0, 3 pi / 2]) and "holdout"
(the transfer task, theta in the held-out [3 pi / 2, 2 pi], ``HOLDOUT``).

The env logic (directions, features, reward terms with ``cfrc_ext``, health, resets) is written
against ``arrays``' namespace (``torch_logic``): on the warp backend it runs in torch on the
physics' device. Directions and start states are drawn on the host (the native backend's
draws), and a reset's geom poses come to the host to place the ant on the ground, on the steps
that reset some.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from motion import quaternion as quat
from motion.characters import geom_z_extent

from .arrays import copy, float64, namespace
from .base import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ, BatchEnv
from .features import heading, state_features

IMU_SITE = "direction_imu"


@dataclass(frozen=True)
class DirectionConfig:
    """control_hz, physics_hz: policy and simulation rates (those of the imitation task).
    theta_range: directions drawn at reset (radians, world frame, from +x counterclockwise).
    forward_weight, healthy_weight, ctrl_weight, contact_weight: the reward's weights.
    healthy_z: torso heights (m) that count as healthy. contact_force_clip: range cfrc_ext is
    clipped to before squaring. episode_seconds: time limit. action_scale: PD target = neutral
    pose + action * scale * half the joint's range. neutral_pose: "middle" (of each joint's
    range) or "stand" (the model's key). reset_noise: Ant-v3's reset noise scale.
    normal_speed: the speed (m/s) along theta at which ``normalized_reward`` reaches 1."""

    control_hz: float = DEFAULT_CONTROL_HZ
    physics_hz: float = DEFAULT_PHYSICS_HZ
    theta_range: tuple[float, float] = (0.0, 1.5 * math.pi)
    forward_weight: float = 1.0
    healthy_weight: float = 1.0
    ctrl_weight: float = 0.5
    contact_weight: float = 0.0005
    healthy_z: tuple[float, float] = (0.2, 1.0)
    contact_force_clip: tuple[float, float] = (-1.0, 1.0)
    episode_seconds: float = 20.0
    action_scale: float = 1.0
    neutral_pose: str = "middle"
    reset_noise: float = 0.1
    normal_speed: float = 1.0
    nthread: int = 0


#: The transfer task's configuration: the directions pre-training never saw.
HOLDOUT = DirectionConfig(theta_range=(1.5 * math.pi, 2.0 * math.pi))


def add_imu(spec: mujoco.MjSpec) -> None:
    """An accelerometer on a site at the torso's origin: with it MuJoCo computes ``cfrc_ext``."""
    spec.body("torso").add_site(name=IMU_SITE)
    spec.add_sensor(name=IMU_SITE, type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=IMU_SITE)


class DirectionEnv(BatchEnv):
    """The batch interface (``base.BatchEnv``) for the direction task: numpy arrays (N, ...).

    Attributes: ``num_envs``, ``state_size``, ``goal_size`` (2), ``action_size`` (8), ``sim``,
    ``rng`` (everything random comes from it), ``theta`` (N,) each environment's direction,
    ``steps`` (N,) control steps since its reset. ``diagnostics``: the info arrays that are not
    terms of the reward (trainers and evaluations report them apart).
    """

    Config = DirectionConfig
    torch_logic = True
    diagnostics: tuple[str, ...] = ("normalized_reward",)
    _snapshot_fields = ("theta", "steps")

    def __init__(self, num_envs: int = 16, seed: int | None = None, config: DirectionConfig | None = None, *,
                 character: str = "ant", backend: str = "native", device: str = "cpu"):
        if character != "ant":
            raise ValueError(f"the direction task is defined for the ant, not the {character}")
        self.config = cfg = config or DirectionConfig()
        lo, hi = cfg.theta_range
        if not lo <= hi:
            raise ValueError(f"theta_range must be (low, high) with low <= high, got {cfg.theta_range}")
        if cfg.neutral_pose not in ("middle", "stand"):
            raise ValueError(f"neutral_pose must be 'middle' or 'stand', got {cfg.neutral_pose!r}")
        self._init_physics("ant", num_envs, seed, cfg.physics_hz, cfg.control_hz, cfg.nthread, backend, edit=add_imu,
                           device=device)
        ch = self.character
        model = self.model
        self.state_size = ch.state_size
        self.goal_size = 2
        self.action_size = model.nu
        self._torso = ch.body_id("torso")
        root_joint = model.body_jntadr[self._torso]
        self._free_qpos = int(model.jnt_qposadr[root_joint])
        hinge_of = model.actuator_trnid[:, 0]
        self._hinge_qpos = model.jnt_qposadr[hinge_of]
        self._hinge_range = model.jnt_range[hinge_of]
        ctrl_lo, ctrl_hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        half_range = 0.5 * (ctrl_hi - ctrl_lo)
        stand = model.key("stand").qpos.copy()
        default_target = 0.5 * (ctrl_lo + ctrl_hi) if cfg.neutral_pose == "middle" else stand[self._hinge_qpos]
        self._start_qpos = stand
        self._start_qpos[self._hinge_qpos] = default_target
        # the PD mapping's constants as the env's kind of array (on the device with torch_arrays)
        self._default_target, self._half_range = self._array(default_target), self._array(half_range)
        self._max_steps = int(round(cfg.episode_seconds * cfg.control_hz))
        # bound here: the native batch fills only the fields bound (read through ``live``)
        self.sim.data("cfrc_ext"), self.sim.data("geom_xpos"), self.sim.data("geom_xmat")
        N = num_envs
        self.theta = self._array(np.zeros(N))
        self.steps = self._array(np.zeros(N, dtype=np.int64))

    # --- resets -----------------------------------------------------------------------------

    def _start_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n noisy start states (qpos (n, nq), qvel (n, nv)) in the neutral pose, not yet on the ground."""
        s, f = self.config.reset_noise, self._free_qpos
        qpos = self._start_qpos + self.rng.uniform(-s, s, size=(n, self.model.nq))
        qpos[:, f + 3:f + 7] = quat.normalize(qpos[:, f + 3:f + 7])
        qpos[:, self._hinge_qpos] = np.clip(qpos[:, self._hinge_qpos], self._hinge_range[:, 0], self._hinge_range[:, 1])
        qvel = s * self.rng.standard_normal((n, self.model.nv))
        return qpos, qvel

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        lo, hi = self.config.theta_range
        self.theta[ids] = self._array(self.rng.uniform(lo, hi, size=len(ids)))
        self.steps[ids] = 0
        qpos, qvel = self._start_states(len(ids))
        # The height noise is a drop: the lowest geom starts 0 .. reset_noise / 2 above the ground.
        self._set_start_state(ids, qpos, qvel)
        lowest = geom_z_extent(self.model, geom_xpos=self._host(self.sim.live("geom_xpos")[ids]),
                               geom_xmat=self._host(self.sim.live("geom_xmat")[ids]))[0].min(axis=1)
        clearance = np.abs(qpos[:, self._free_qpos + 2] - self._start_qpos[self._free_qpos + 2]) / 2
        qpos[:, self._free_qpos + 2] += clearance - lowest
        self._set_start_state(ids, qpos, qvel)

    # --- observations -----------------------------------------------------------------------

    def observe(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(state (k, S), goal (k, 2)) of simulations ``ids`` (all by default) in their current
        states (after ``step``, ``reset``, or a ``sim.set_state`` of one's own)."""
        lin, ang = self.sim.body_velocities(ids)
        xpos, xquat = self.sim.live("xpos")[ids], self.sim.live("xquat")[ids]
        state = state_features(xpos[:, 1:], xquat[:, 1:], lin[:, 1:], ang[:, 1:])
        relative = self.theta[ids] - heading(xquat[:, self._torso])
        xp = namespace(relative)
        return state, xp.stack([xp.cos(relative), xp.sin(relative)], axis=1)

    # --- the API (snapshot, restore and reset: BatchEnv's) -----------------------------------

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu): the neutral pose plus the action times
        ``action_scale`` times half of each joint's range."""
        return self._default_target + actions * (self.config.action_scale * self._half_range)

    def healthy(self) -> np.ndarray:
        """(N,) whether each simulation's state is finite and its torso within ``healthy_z``."""
        lo, hi = self.config.healthy_z
        qpos, qvel = self.sim.live("qpos"), self.sim.live("qvel")
        xp = namespace(qpos)
        z = qpos[:, self._free_qpos + 2]
        finite = xp.isfinite(qpos).all(axis=1) & xp.isfinite(qvel).all(axis=1)
        return finite & (z >= lo) & (z <= hi)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every environment one control step. Returns (state, goal, reward (N,),
        terminated (N,), truncated (N,), info) with info holding each reward term (N,)
        ("forward", "healthy", "ctrl_cost", "contact_cost"), ``final_state``/``final_goal``/
        ``done`` for finished environments, ``normalized_reward`` (N,) in [0, 1] and
        ``errors`` (per simulation messages: MuJoCo failures, non-finite actions and states)."""
        cfg, sim = self.config, self.sim
        actions, errors = self._checked_actions(actions)
        xp = namespace(actions)
        actions = xp.clip(actions, -1.0, 1.0)
        com_before = copy(sim.live("subtree_com")[:, self._torso, :2])
        self._step_physics(self.targets(actions), errors)
        self.steps += 1

        velocity = (sim.live("subtree_com")[:, self._torso, :2] - com_before) / sim.dt
        forward = velocity[:, 0] * xp.cos(self.theta) + velocity[:, 1] * xp.sin(self.theta)
        healthy = self.healthy()
        failed_now = self._failures(errors)
        lo, hi = cfg.contact_force_clip
        terms = {
            "forward": forward,
            "healthy": float64(healthy),
            "ctrl_cost": xp.square(actions).sum(axis=1),
            "contact_cost": xp.square(xp.clip(sim.live("cfrc_ext"), lo, hi)).sum(axis=(1, 2)),
        }
        terms = {k: xp.where(failed_now, 0.0, v) for k, v in terms.items()}
        reward = (cfg.forward_weight * terms["forward"] + cfg.healthy_weight * terms["healthy"]
                  - cfg.ctrl_weight * terms["ctrl_cost"] - cfg.contact_weight * terms["contact_cost"])
        terminated = ~healthy | failed_now
        truncated = ~terminated & (self.steps >= self._max_steps)
        info: dict = dict(terms)
        best = cfg.forward_weight * cfg.normal_speed + cfg.healthy_weight
        info["normalized_reward"] = xp.clip(reward / best, 0.0, 1.0)
        info["errors"] = errors
        state, goal = self._autoreset(*self.observe(), terminated, truncated, info)
        return state, goal, reward, terminated, truncated, info

