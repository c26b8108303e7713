"""What the transfer tasks of the characters with motion data (heading, carry, dribble; humanoid,
biped, T-Rex) share: a character standing in the task's scene on N batched simulations, driven as
on the imitation task.

The frozen primitives were pre-trained on ``ImitationEnv``, so everything they see and do is
that task's: ``state`` (N, 1 + 13 B) is ``state_features`` of the character's B bodies alone
(the scene's bodies come after them in the model and are left out), and actions (N, nu) are PD
targets through the same ``PDTargets``. A task adds its own bodies to the model (``_scene``,
an MjSpec edit applied after the character's ground sensors, so objects touching the floor are
never a fall), draws its goal at reset (``_reset_task``), observes ``goal`` (N, G) in the
character's heading frame (``_goal``), and rewards each step (``_reward_terms``, each term and
the reward in [0, 1]).

Episodes start (``start="default"``) in the character's default pose (the model's ``qpos0``,
z-up, facing +x at the origin) with uniform noise of +-``reset_noise`` rad on the hinge angles
(kept within their ranges) and normal noise of scale ``reset_noise`` rad/s on the hinge
velocities (the root at rest), or (``start="reference"``) in a reference state of the
pre-training corpus ``clips``: a random frame of a random clip, as in pre-training (its pose
and velocities, turned and moved so that the root faces +x at the origin). Either is lowered
so that the lowest geom of the character touches the ground. An episode ends (terminated) when a body
other than the feet touches the ground (``Simulation.ground_contact``), when MuJoCo fails in
that simulation, on a non-finite action or state; it is truncated at ``episode_seconds``.
Finished environments reset inside the same step (``base.BatchEnv``).

A task whose own logic is written against ``arrays``' namespace (``torch_logic``: heading,
carry, dribble) runs in torch on the warp backend's device, as the imitation task does; start
states are drawn on the host (the native backend's draws) and the reset worlds' geom poses come to the host to lower
them onto the ground, on the steps that reset some.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from motion import quaternion as quat
from motion.characters import geom_z_extent
from motion.characters import load as load_character

from .arrays import copy, namespace
from .base import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ, BatchEnv
from .features import heading, state_features, yaw_quat
from .pd_targets import PDTargets
from .reference import aligned_state, build_reference, load_motions, sample_starts


@dataclass(frozen=True)
class TransferConfig:
    """control_hz, physics_hz: policy and simulation rates (Hz; the imitation task's, at which
    the primitives were trained). episode_seconds: time limit (s). action_scale: PD targets as
    on the imitation task (``PDTargets``). reset_noise: start-state noise (rad on hinge angles,
    rad/s on hinge velocities) of the default start. start: "default" (the default pose) or
    "reference" (reference states of ``clips``, files or ``CharacterMotion``s of the
    character: the primitive set's pre-training corpus). nthread: the batch's threads (0: all
    CPUs)."""

    control_hz: float = DEFAULT_CONTROL_HZ
    physics_hz: float = DEFAULT_PHYSICS_HZ
    episode_seconds: float = 20.0
    action_scale: float = 1.0
    reset_noise: float = 0.02
    start: str = "default"
    clips: tuple = ()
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
                 config: TransferConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        self.config = cfg = config or self.Config()
        self._init_physics(character, num_envs, seed, cfg.physics_hz, cfg.control_hz, cfg.nthread, backend,
                           edit=self._scene, device=device)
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
        self.steps = self._array(np.zeros(num_envs, dtype=np.int64))
        self._reference = self._start_reference(character, cfg)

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

    def _start_reference(self, character: str, cfg: TransferConfig):
        """The reference corpus of ``start="reference"`` (None for the default start)."""
        if cfg.start == "default":
            if cfg.clips:
                raise ValueError('clips are the reference states of start="reference"; the default start takes none')
            return None
        if cfg.start != "reference":
            raise ValueError(f'start must be "default" or "reference", not {cfg.start!r}')
        if not cfg.clips:
            raise ValueError('start="reference" needs the clips to start from (the primitive set\'s corpus)')
        plain = load_character(character)
        if plain.model.nq != self._hinge_qpos.max() + 1 or plain.model.nv != self._hinge_dof.max() + 1:
            raise RuntimeError("the character's coordinates must come first in the task's model")
        return build_reference(plain, load_motions(plain, list(cfg.clips), cfg.control_hz), cfg.control_hz)

    def _start_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        if self._reference is not None:
            return self._reference_states(n)
        s = self.config.reset_noise
        qpos = np.tile(self.model.qpos0, (n, 1))
        noisy = qpos[:, self._hinge_qpos] + self.rng.uniform(-s, s, size=(n, len(self._hinge_qpos)))
        qpos[:, self._hinge_qpos] = np.clip(noisy, self._hinge_range[:, 0], self._hinge_range[:, 1])
        qvel = np.zeros((n, self.model.nv))
        qvel[:, self._hinge_dof] = s * self.rng.standard_normal((n, len(self._hinge_dof)))
        return qpos, qvel

    def _reference_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(qpos (n, nq), qvel (n, nv)): reference states drawn as in pre-training, turned and
        moved so that each root faces +x at the origin; the scene's coordinates at rest."""
        ref = self._reference
        clips, frames = sample_starts(ref, self.rng, n)
        rows = ref.start[clips] + frames
        yaw = -heading(ref.xquat[rows, 0])
        placed = quat.rotate(yaw_quat(yaw), ref.qpos[rows, 0:3])
        char_q, char_v = aligned_state(ref, rows, yaw, -placed[:, :2], 0, 0)
        qpos, qvel = np.tile(self.model.qpos0, (n, 1)), np.zeros((n, self.model.nv))
        qpos[:, :char_q.shape[1]], qvel[:, :char_v.shape[1]] = char_q, char_v
        return qpos, qvel

    def footprint(self, height: float) -> float:
        """How far (m, horizontally) from its root the character reaches with the geoms that come
        lower than ``height`` (m) above the ground, standing in the default pose (bounding
        spheres): an object of that height placed nearer would start inside the character."""
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        geoms = self._character_geoms
        low = geom_z_extent(self.model, data)[0][geoms]
        below = geoms[low - low.min() < height]
        reach = np.linalg.norm(data.geom_xpos[below, :2] - data.xpos[1, :2], axis=1) + self.model.geom_rbound[below]
        return float(reach.max())

    def _clear_of_character(self, points: np.ndarray, clearance: float) -> np.ndarray:
        """(k, 2) ``points`` (world frame, m) nearer than ``clearance`` to the character (at the
        origin at reset) moved out along their direction to ``clearance``; the rest unchanged."""
        distance = np.linalg.norm(points, axis=1)
        near = distance < clearance
        out = points.copy()
        out[near] *= (clearance / np.maximum(distance[near], 1e-12))[:, None]
        out[near & (distance < 1e-12)] = (clearance, 0.0)  # no direction to keep: ahead of it
        return out

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        self.steps[ids] = 0
        qpos, qvel = self._start_states(len(ids))
        self._reset_task(ids, qpos, qvel)
        self._set_start_state(ids, qpos, qvel)
        lowest = geom_z_extent(self.model, geom_xpos=self._host(self.sim.live("geom_xpos")[ids]),
                               geom_xmat=self._host(self.sim.live("geom_xmat")[ids]))[0]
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
        return self.sim.live("subtree_com")[:, 1]

    def root_frame(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """The heading frames of simulations ``ids``: root positions (k, 3) and yaws (k,) rad."""
        return self.sim.live("xpos")[ids, 1], heading(self.sim.live("xquat")[ids, 1])

    def observe(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(state (k, S), goal (k, G)) of simulations ``ids`` (all by default) in their current
        states (after ``step``, ``reset``, or a ``sim.set_state`` of one's own)."""
        lin, ang = self.sim.body_velocities(ids)
        c = self._bodies
        state = state_features(self.sim.live("xpos")[ids, c], self.sim.live("xquat")[ids, c], lin[:, c], ang[:, c])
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
        com_before = copy(self.com()[:, :2])
        self._before_step()
        self._step_physics(self.pd.targets(actions), errors)
        self.steps += 1
        failed_now = self._failures(errors)
        with np.errstate(invalid="ignore"):  # a failed simulation's terms are NaN, and replaced
            terms = self._reward_terms((self.com()[:, :2] - com_before) / self.sim.dt)
        terms = {k: namespace(v).where(failed_now, 0.0, v) for k, v in terms.items()}
        reward = terms.pop("reward")
        self._after_step()
        terminated = self.sim.ground_contact() | failed_now
        truncated = ~terminated & (self.steps >= self._max_steps)
        info: dict = dict(terms)
        info["errors"] = errors
        state, goal = self._autoreset(*self.observe(), terminated, truncated, info)
        return state, goal, reward, terminated, truncated, info
