"""What the humanoid transfer tasks (heading, carry, dribble) share: a character standing in the
task's scene on N batched simulations, driven as on the imitation task.

The frozen primitives were pre-trained on ``ImitationEnv``, so everything they see and do is
that task's: ``state`` (N, 1 + 13 B) is ``state_features`` of the character's B bodies alone
(the scene's bodies come after them in the model and are left out), and actions (N, nu) are PD
targets through the same ``PDTargets``. A task adds its own bodies to the model (``_scene``,
an MjSpec edit applied after the character's ground sensors, so objects touching the floor are
never a fall), draws its goal at reset (``_reset_task``), observes ``goal`` (N, G) in the
character's heading frame (``_goal``), and rewards each step (``_reward_terms``, each term and
the reward in [0, 1]).

Episodes start in the character's default pose (the model's ``qpos0``, z-up, facing +x) with
uniform noise of +-``reset_noise`` rad on the hinge angles (kept within their ranges) and
normal noise of scale ``reset_noise`` rad/s on the hinge velocities (the root at rest), lowered
so that the lowest geom of the character touches the ground. An episode ends (terminated) when a body
other than the feet touches the ground (``Simulation.ground_contact``), when MuJoCo fails in
that simulation, on a non-finite action or state; it is truncated at ``episode_seconds``.
Finished environments reset inside the same step, as in ``ImitationEnv``.

``delivery_terms``: the reward terms of the tasks that move an object to a target (carry,
dribble).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from motion.characters import geom_z_extent

from .features import heading, state_features
from .imitation_env import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ
from .pd_targets import PDTargets
from .sim import Simulation
from .tasks import SnapshotEnv


@dataclass(frozen=True)
class TransferConfig:
    """control_hz, physics_hz: policy and simulation rates (Hz; the imitation task's, at which
    the primitives were trained). episode_seconds: time limit (s). action_scale: PD targets as
    on the imitation task (``PDTargets``). reset_noise: start-state noise (rad on hinge angles,
    rad/s on hinge velocities). nthread: the batch's threads (0: all CPUs)."""

    control_hz: float = DEFAULT_CONTROL_HZ
    physics_hz: float = DEFAULT_PHYSICS_HZ
    episode_seconds: float = 20.0
    action_scale: float = 1.0
    reset_noise: float = 0.02
    nthread: int = 0


class TransferEnv(SnapshotEnv, ABC):
    """The batch interface of ``ImitationEnv`` (see ``imitation.tasks``) for a task with a goal
    of its own. Attributes: ``num_envs``, ``state_size``, ``goal_size``, ``action_size``,
    ``sim``, ``rng`` (everything random comes from it), ``pd`` (the action mapping), ``steps``
    (N,) control steps since each environment's reset. ``diagnostics``: the info arrays that are
    not terms of the reward (trainers and evaluations report them apart)."""

    goal_size: int = 0
    diagnostics: tuple[str, ...] = ()

    def __init__(self, character: str, num_envs: int, seed: int | None, config: TransferConfig):
        self.config = cfg = config
        self.sim = Simulation(character, num_envs, cfg.physics_hz, cfg.control_hz, cfg.nthread, edit=self._scene)
        self.character = self.sim.character
        model = self.model = self.sim.model
        # The character is the tree under body 1; the scene's bodies, added after it, follow.
        in_character = model.body_rootid[1:] == 1
        B = int(in_character.sum())
        if not in_character[:B].all():
            raise RuntimeError("the scene's bodies must come after the character's in the model")
        self._bodies = slice(1, 1 + B)
        self.num_envs = num_envs
        self.state_size = 1 + 13 * B
        self.action_size = model.nu
        self.rng = np.random.default_rng(seed)
        self.pd = PDTargets(model, cfg.action_scale)
        hinges = model.actuator_trnid[:, 0]
        self._hinge_qpos, self._hinge_dof = model.jnt_qposadr[hinges], model.jnt_dofadr[hinges]
        self._hinge_range = model.jnt_range[hinges]
        self._root_z = int(model.jnt_qposadr[model.body_jntadr[1]]) + 2
        self._character_geoms = np.flatnonzero((model.geom_bodyid >= 1) & (model.geom_bodyid < 1 + B))
        self._max_steps = int(round(cfg.episode_seconds * cfg.control_hz))
        b = self.sim.batch
        self._geom_xpos, self._geom_xmat = b.bind("geom_xpos"), b.bind("geom_xmat")
        self.steps = np.zeros(num_envs, dtype=np.int64)

    # --- what a task defines ----------------------------------------------------------------

    def _scene(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies, sensors and equalities to the character's spec (none here)."""

    @abstractmethod
    def _reset_task(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Draw the goals of environments ``ids`` (k,) and place the scene: into their start
        state rows ``qpos`` (k, nq), ``qvel`` (k, nv) (the scene's free joints) and the scene
        state of the simulations (mocap bodies, equalities)."""

    @abstractmethod
    def _goal(self, ids, lin: np.ndarray, ang: np.ndarray) -> np.ndarray:
        """(k, G) goals of simulations ``ids``; ``lin``/``ang`` (k, nbody, 3) their bodies' world
        velocities."""

    def _before_step(self) -> None:
        """Record what the reward needs from before the physics step (nothing here)."""

    @abstractmethod
    def _reward_terms(self, com_velocity: np.ndarray) -> dict[str, np.ndarray]:
        """Reward terms (N,) and "reward" (N,) of the step just taken; ``com_velocity`` (N, 2)
        the character's horizontal centre-of-mass velocity over it (m/s)."""

    def _after_step(self) -> None:
        """Change task state for the next step (after the reward, before observing)."""

    # --- resets -----------------------------------------------------------------------------

    def _start_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        s = self.config.reset_noise
        qpos = np.tile(self.model.qpos0, (n, 1))
        noisy = qpos[:, self._hinge_qpos] + self.rng.uniform(-s, s, size=(n, len(self._hinge_qpos)))
        qpos[:, self._hinge_qpos] = np.clip(noisy, self._hinge_range[:, 0], self._hinge_range[:, 1])
        qvel = np.zeros((n, self.model.nv))
        qvel[:, self._hinge_dof] = s * self.rng.standard_normal((n, len(self._hinge_dof)))
        return qpos, qvel

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        self.steps[ids] = 0
        qpos, qvel = self._start_states(len(ids))
        self._reset_task(ids, qpos, qvel)
        self._set_state(ids, qpos, qvel)
        lowest = geom_z_extent(self.model, geom_xpos=self._geom_xpos[ids], geom_xmat=self._geom_xmat[ids])[0]
        qpos[:, self._root_z] -= lowest[:, self._character_geoms].min(axis=1)
        self._set_state(ids, qpos, qvel)

    def _around(self, centres: np.ndarray, distance: tuple[float, float]) -> np.ndarray:
        """(k, 2) points at distances drawn uniformly from ``distance`` (m) in directions drawn
        uniformly, from ``centres`` (k, 2)."""
        r = self.rng.uniform(distance[0], distance[1], size=len(centres))
        phi = self.rng.uniform(0.0, 2.0 * np.pi, size=len(centres))
        return centres + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)

    def _set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        errors = self.sim.set_state(ids, qpos, qvel)
        if len(errors.ids):
            raise RuntimeError(f"simulation {int(errors.ids[0])} cannot start: {errors.messages[0]}")

    # --- observations -----------------------------------------------------------------------

    def com(self) -> np.ndarray:
        """(N, 3) the character's whole-body centre of mass, world frame (m)."""
        return self.sim.subtree_com[:, 1]

    def root_frame(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """The heading frames of simulations ``ids``: root positions (k, 3) and yaws (k,) rad."""
        return self.sim.xpos[ids, 1], heading(self.sim.xquat[ids, 1])

    def observe(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(state (k, S), goal (k, G)) of simulations ``ids`` (all by default) in their current
        states (after ``step``, ``reset``, or a ``sim.set_state`` of one's own)."""
        lin, ang = self.sim.body_velocities(ids)
        c = self._bodies
        state = state_features(self.sim.xpos[ids, c], self.sim.xquat[ids, c], lin[:, c], ang[:, c])
        return state, self._goal(ids, lin, ang)

    # --- the API (snapshot, restore and reset: SnapshotEnv's) --------------------------------

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu), as on the imitation task."""
        return self.pd.targets(actions)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every environment one control step. Returns (state, goal, reward (N,),
        terminated (N,), truncated (N,), info) with info holding each reward term (N,),
        ``final_state``/``final_goal``/``done`` for finished environments and ``errors`` (per
        simulation messages: MuJoCo failures, non-finite actions and states)."""
        N = self.num_envs
        actions = np.asarray(actions, dtype=np.float64).reshape(N, self.action_size)
        bad_action = ~np.isfinite(actions).all(axis=1)
        errors: dict[int, str] = {int(i): "non-finite action" for i in np.flatnonzero(bad_action)}
        actions = np.where(bad_action[:, None], 0.0, actions)
        com_before = self.com()[:, :2].copy()
        self._before_step()
        failed = self.sim.step(self.pd.targets(actions))
        errors.update({int(i): f"MuJoCo: {m}" for i, m in zip(failed.ids, failed.messages)})
        self.steps += 1
        unstable = ~(np.isfinite(self.sim.qpos).all(axis=1) & np.isfinite(self.sim.qvel).all(axis=1))
        errors.update({int(i): "non-finite state" for i in np.flatnonzero(unstable) if int(i) not in errors})
        failed_now = np.zeros(N, dtype=bool)
        failed_now[list(errors)] = True

        with np.errstate(invalid="ignore"):  # a failed simulation's terms are NaN, and replaced
            terms = self._reward_terms((self.com()[:, :2] - com_before) / self.sim.dt)
        terms = {k: np.where(failed_now, 0.0, v) for k, v in terms.items()}
        reward = terms.pop("reward")
        self._after_step()
        terminated = self.sim.ground_contact() | failed_now
        truncated = ~terminated & (self.steps >= self._max_steps)
        state, goal = self.observe()
        done = np.flatnonzero(terminated | truncated)
        info: dict = dict(terms)
        info["errors"] = errors
        if len(done):
            info["final_state"], info["final_goal"], info["done"] = state[done], goal[done], done
            self._reset_envs(done)
            state[done], goal[done] = self.observe(done)
        return state, goal, reward, terminated, truncated, info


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
    and from the object to the target; metres, m/s. Only reaching the object and the target
    counts beyond ``near`` (m, horizontally): within it r_cv, r_bv are 1, since there is no
    farther to go (a character standing on the target with the ball would otherwise be paid to
    push it away)."""
    c_cv, c_cp, c_bv, c_bp = scales

    def towards(offset: np.ndarray, velocity: np.ndarray, scale: float) -> np.ndarray:
        distance = np.linalg.norm(offset, axis=1)
        speed = (offset * velocity).sum(axis=1) / np.maximum(distance, 1e-9)
        return np.where(distance < near, 1.0, np.exp(-scale * np.square(np.maximum(0.0, target_speed - speed))))

    to_obj = obj[:, :2] - com[:, :2]
    to_target = target[:, :2] - obj[:, :2]
    K = target.shape[1]
    return {"r_cv": towards(to_obj, com_velocity, c_cv),
            "r_cp": np.exp(-c_cp * np.square(to_obj).sum(axis=1)),
            "r_bv": towards(to_target, obj_velocity, c_bv),
            "r_bp": np.exp(-c_bp * np.square(target - obj[:, :K]).sum(axis=1))}
