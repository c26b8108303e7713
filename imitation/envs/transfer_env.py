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
Finished environments reset inside the same step (``base.BatchEnv``).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from motion.characters import geom_z_extent

from .base import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ, BatchEnv
from .features import heading, state_features
from .pd_targets import PDTargets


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


class TransferEnv(BatchEnv, ABC):
    """The batch interface (``base.BatchEnv``) for a task with a goal of its own. Attributes: ``num_envs``, ``state_size``, ``goal_size``, ``action_size``,
    ``sim``, ``rng`` (everything random comes from it), ``pd`` (the action mapping), ``steps``
    (N,) control steps since each environment's reset. ``diagnostics``: the info arrays that are
    not terms of the reward (trainers and evaluations report them apart)."""

    Config = TransferConfig
    goal_size: int = 0
    diagnostics: tuple[str, ...] = ()

    def __init__(self, character: str = "humanoid", num_envs: int = 16, seed: int | None = None,
                 config: TransferConfig | None = None, *, backend: str = "native"):
        self.config = cfg = config or self.Config()
        self._init_physics(character, num_envs, seed, cfg.physics_hz, cfg.control_hz, cfg.nthread, backend,
                           edit=self._scene)
        model = self.model
        # The character is the tree under body 1; the scene's bodies, added after it, follow.
        in_character = model.body_rootid[1:] == 1
        B = int(in_character.sum())
        if not in_character[:B].all():
            raise RuntimeError("the scene's bodies must come after the character's in the model")
        self._bodies = slice(1, 1 + B)
        self.state_size = 1 + 13 * B
        self.action_size = model.nu
        self.pd = PDTargets(model, cfg.action_scale)
        hinges = model.actuator_trnid[:, 0]
        self._hinge_qpos, self._hinge_dof = model.jnt_qposadr[hinges], model.jnt_dofadr[hinges]
        self._hinge_range = model.jnt_range[hinges]
        self._root_z = int(model.jnt_qposadr[model.body_jntadr[1]]) + 2
        self._character_geoms = np.flatnonzero((model.geom_bodyid >= 1) & (model.geom_bodyid < 1 + B))
        self._max_steps = int(round(cfg.episode_seconds * cfg.control_hz))
        self._geom_xpos, self._geom_xmat = self.sim.data("geom_xpos"), self.sim.data("geom_xmat")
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
        self._set_start_state(ids, qpos, qvel)
        lowest = geom_z_extent(self.model, geom_xpos=self._geom_xpos[ids], geom_xmat=self._geom_xmat[ids])[0]
        qpos[:, self._root_z] -= lowest[:, self._character_geoms].min(axis=1)
        self._set_start_state(ids, qpos, qvel)

    def _around(self, centres: np.ndarray, distance: tuple[float, float]) -> np.ndarray:
        """(k, 2) points at distances drawn uniformly from ``distance`` (m) in directions drawn
        uniformly, from ``centres`` (k, 2)."""
        r = self.rng.uniform(distance[0], distance[1], size=len(centres))
        phi = self.rng.uniform(0.0, 2.0 * np.pi, size=len(centres))
        return centres + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)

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

    # --- the API (snapshot, restore and reset: BatchEnv's) -----------------------------------

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu), as on the imitation task."""
        return self.pd.targets(actions)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every environment one control step. Returns (state, goal, reward (N,),
        terminated (N,), truncated (N,), info) with info holding each reward term (N,),
        ``final_state``/``final_goal``/``done`` for finished environments and ``errors`` (per
        simulation messages: MuJoCo failures, non-finite actions and states)."""
        actions, errors = self._checked_actions(actions)
        com_before = self.com()[:, :2].copy()
        self._before_step()
        self._step_physics(self.pd.targets(actions), errors)
        self.steps += 1
        failed_now = self._failures(errors)
        with np.errstate(invalid="ignore"):  # a failed simulation's terms are NaN, and replaced
            terms = self._reward_terms((self.com()[:, :2] - com_before) / self.sim.dt)
        terms = {k: np.where(failed_now, 0.0, v) for k, v in terms.items()}
        reward = terms.pop("reward")
        self._after_step()
        terminated = self.sim.ground_contact() | failed_now
        truncated = ~terminated & (self.steps >= self._max_steps)
        info: dict = dict(terms)
        info["errors"] = errors
        state, goal = self._autoreset(*self.observe(), terminated, truncated, info)
        return state, goal, reward, terminated, truncated, info
