"""The imitation task on N batched simulations: DeepMimic's task as the MCP paper sets it.

At reset each environment draws a clip and a start frame uniformly (reference state
initialisation) and starts in that reference state. Each step applies PD targets, advances the
reference one control step, and with probability ``switch_prob`` switches the reference to a
random frame of a random clip, aligned in yaw and position to where the previous reference was.
Observations: ``state`` (N, S) the character's features and ``goal`` (N, 2 S) the reference's
features at the next two control steps, both in the simulated character's heading frame.
An episode ends (terminated) when a body other than the feet touches the ground, when MuJoCo
fails in that simulation, or on a non-finite action; it is truncated at the end of its clip or
at the time limit. A cyclic clip (``loop``) does not end: at its end the reference starts its
next cycle, placed where the last one ended. Finished environments are reset inside the same
step (their last observations are returned in ``info["final_state"]``/``info["final_goal"]``).

On ``backend="warp"`` the env logic runs in torch on the physics' device (``torch_arrays``:
the same code and formulas on tensors, ``arrays``' namespace; the physics' own arrays as
zero-copy views): observations, rewards and terminations are tensors there, actions may be.
Starts and switches are still drawn by the env's numpy ``rng`` (the same draws as on the native
backend); what comes to the host each step are index sets (finished, fresh and wrapping
environments) and failure flags, syncs rather than copies of the state.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arrays import copy, namespace
from .base import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ, BatchEnv
from .features import body_features, heading, placed_features
from .pd_targets import PDTargets
from .reference import aligned, aligned_root, aligned_state, build_reference, load_motions, sample_starts
from .reward import RewardConfig, imitation_reward



@dataclass(frozen=True)
class ImitationConfig:
    """control_hz: policy rate. physics_hz: simulation rate (a whole multiple). episode_seconds:
    time limit. switch_prob: per-step probability of switching the reference clip.
    action_scale: PD target = default pose + action * scale * the joint's reach, the larger
    distance from the default angle to an end of its range (``PDTargets``: so a in [-1, 1]
    reaches the whole range: a knee, range [-3.14, 0], bends fully at a = -1; a > 0 clamps at
    straight)."""

    control_hz: float = DEFAULT_CONTROL_HZ
    physics_hz: float = DEFAULT_PHYSICS_HZ
    episode_seconds: float = 20.0
    switch_prob: float = 0.0
    action_scale: float = 1.0
    reward: RewardConfig = field(default_factory=RewardConfig)
    nthread: int = 0


class ImitationEnv(BatchEnv):
    """The batch interface (``base.BatchEnv``): arrays of shape (N, ...), no copies of the
    simulation state beyond what the features need: numpy on the native backend
    (``torch.from_numpy`` on them shares memory), torch tensors on the warp backend's device.

    character: "humanoid", "biped" or "trex"; clips: files (BVH, keyframes, clip or
    character-motion .npz) or CharacterMotion objects; seed: everything random comes from it;
    backend: the physics (``physics.BACKENDS``), on ``device`` ("cpu"; "cuda" for backend "warp").
    """

    Config = ImitationConfig
    torch_logic = True
    _snapshot_fields = ("clip", "frame", "steps", "yaw", "offset", "_fresh", "_ahead_rows")

    def __init__(self, character: str, clips: list, num_envs: int = 16, seed: int | None = None,
                 config: ImitationConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        self.config = cfg = config or ImitationConfig()
        self._init_physics(character, num_envs, seed, cfg.physics_hz, cfg.control_hz, cfg.nthread, backend,
                           device=device)
        ch = self.character
        model = ch.model
        self.ref = build_reference(ch, load_motions(ch, list(clips), cfg.control_hz), cfg.control_hz)
        # the reference as the env logic reads it: the host's, or a copy on the device
        self._ref = self.ref.on_device(self._torch_device) if self.torch_arrays else self.ref
        self.state_size = ch.state_size
        self.goal_size = 2 * ch.state_size
        self.action_size = model.nu
        # Bodies (world excluded) in model order: parents for local rotations, end effectors, feet.
        self._parents = model.body_parentid[1:] - 1
        self._end_effectors = np.array([ch.body_id(n) - 1 for n in ch.end_effectors])
        root_joint = model.body_jntadr[1]
        self._free_qpos, self._free_qvel = int(model.jnt_qposadr[root_joint]), int(model.jnt_dofadr[root_joint])
        self._vel_dofs = np.arange(self._free_qvel + 3, model.nv)
        self.pd = PDTargets(model, cfg.action_scale)
        self._max_steps = int(round(cfg.episode_seconds * cfg.control_hz))
        N = num_envs
        self.clip = self._array(np.zeros(N, dtype=np.int64))
        self.frame = self._array(np.zeros(N, dtype=np.int64))
        self.steps = self._array(np.zeros(N, dtype=np.int64))
        self.yaw = self._array(np.zeros(N))
        self.offset = self._array(np.zeros((N, 2)))
        self._fresh = self._array(np.zeros(N, dtype=bool))  # reset since the last physics step
        self._ahead_rows = self._array(np.full(N, -1))  # rows of the cached first goal frame (-1: none)
        self._ahead: dict[str, np.ndarray] = {}

    # --- reference bookkeeping -------------------------------------------------------------

    def _rows(self, ahead: int = 0) -> np.ndarray:
        return self._ref.start[self.clip] + self.frame + ahead

    def _reset_envs(self, ids: np.ndarray, starts: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Reference state initialisation of ``ids`` (at ``starts``, clips and frames, or drawn).
        Their simulations get the reference state without a kinematics pass: the reference's
        precomputed kinematics stand for it (see ``_bodies``), and the next step computes
        everything from the state anyway."""
        if len(ids) == 0:
            return
        clips, frames = sample_starts(self.ref, self.rng, len(ids)) if starts is None else starts
        self.clip[ids], self.frame[ids] = self._array(clips), self._array(frames)
        self.yaw[ids] = 0.0
        self.offset[ids] = 0.0
        self.steps[ids] = 0
        qpos, qvel = aligned_state(self._ref, self._rows()[ids], self.yaw[ids], self.offset[ids],
                                   self._free_qpos, self._free_qvel)
        self.sim.set_state(ids, qpos, qvel, forward=False)
        self._fresh[ids] = True

    def _switch(self, ids: np.ndarray) -> None:
        """New clips and frames for ``ids``, aligned so that the new reference's root continues
        the old one's horizontal position and heading."""
        if len(ids) == 0:
            return
        rows = self._rows()[ids]
        clips, frames = sample_starts(self.ref, self.rng, len(ids))
        self._jump(ids, self._array(clips), self._array(frames), anchor_rows=rows)

    def _wrap(self, ids: np.ndarray) -> None:
        """Cyclic clips of ``ids`` at their end start over, from their first frame placed where
        their last frame is: the next cycle, as DeepMimic loops a clip (the two frames between the
        last one with a goal and the end are skipped)."""
        if len(ids) == 0:
            return
        clips = self.clip[ids]
        last = self._ref.start[clips] + self._ref.length[clips] - 1
        self._jump(ids, clips, self._array(np.zeros(len(ids), dtype=np.int64)), anchor_rows=last)

    def _jump(self, ids: np.ndarray, clips: np.ndarray, frames: np.ndarray, anchor_rows: np.ndarray) -> None:
        """Move the references of ``ids`` to ``clips``/``frames``, turned and shifted so that
        their root's horizontal position and heading are those of reference rows
        ``anchor_rows`` in each environment's current placement."""
        self._ahead_rows[ids] = -1  # their cached reference frame no longer applies
        old = aligned(self._ref, anchor_rows, self.yaw[ids], self.offset[ids])
        self.clip[ids], self.frame[ids] = clips, frames
        new_rows = self._rows()[ids]
        yaw = heading(old["xquat"][:, 0]) - heading(self._ref.xquat[new_rows, 0])
        self.yaw[ids] = yaw
        turned = aligned(self._ref, new_rows, yaw, self._array(np.zeros((len(ids), 2))))
        self.offset[ids] = old["xpos"][:, 0, :2] - turned["xpos"][:, 0, :2]

    # --- observations -----------------------------------------------------------------------

    def _bodies(self, stepped: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Every simulated body (world excluded) as the reward and the features need it: from
        the simulations (or ``stepped``, bodies read since the last step), and for environments
        just reset (not stepped since) from their reference's precomputed kinematics, which is
        what MuJoCo would compute for that state."""
        if stepped is None:
            sim = self.sim
            lin, ang = sim.body_velocities()
            stepped = {"xpos": sim.live("xpos")[:, 1:], "xquat": sim.live("xquat")[:, 1:], "linvel": lin[:, 1:],
                       "angvel": ang[:, 1:], "com": sim.live("subtree_com")[:, 1], "qvel": sim.live("qvel")}
        bodies = stepped
        fresh = self._nonzero(self._fresh)
        if len(fresh):
            rows = self._rows()[fresh]
            R = self._ref
            ref = {"xpos": R.xpos, "xquat": R.xquat, "linvel": R.linvel, "angvel": R.angvel, "com": R.com,
                   "qvel": R.qvel}
            bodies = {k: copy(v) for k, v in bodies.items()}
            for k, v in bodies.items():
                v[fresh] = ref[k][rows]
        return bodies

    def _features(self, bodies: dict[str, np.ndarray], rows: np.ndarray, yaw: np.ndarray,
                  offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State (n, S) and goal (n, 2S) of n simulated ``bodies`` whose references are at
        ``rows`` (n,) placed by ``yaw``/``offset``: the state from the bodies, both goal frames
        in one pass from the reference's own kinematics (placement and frame composed)."""
        B, R = self.ref.num_bodies, self._ref
        xp = namespace(rows)
        frame_pos, frame_yaw = bodies["xpos"][:, 0], heading(bodies["xquat"][:, 0])
        state = body_features(frame_pos, frame_yaw, xp.concatenate([bodies["xpos"], bodies["linvel"],
                                                                    bodies["angvel"]], axis=1), bodies["xquat"])
        ahead = xp.stack([rows + 1, rows + 2])
        goals = placed_features(frame_pos, frame_yaw, R.vectors[ahead, :3 * B], R.xquat[ahead], yaw, offset)
        # The first goal frame of every environment is the next step's reference for the reward:
        # its root rotation and centre of mass in the environment's world.
        N = self.num_envs
        self._ahead_rows = rows[:N] + 1
        self._ahead = aligned_root(R, rows[:N] + 1, yaw[:N], offset[:N])
        return state, xp.concatenate([goals[0], goals[1]], axis=1)

    def _reference_now(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """What the reward needs of the reference at ``rows`` (N,): its root rotation and centre
        of mass in each environment's world (the previous step's first goal frame where it still
        applies, aligned anew where the reference switched), and its frame-free parts."""
        R = self._ref
        stale = self._nonzero(self._ahead_rows != rows)
        if len(stale) == len(rows):
            placed = aligned_root(R, rows, self.yaw, self.offset)
            root, com = placed["root"], placed["com"]
        else:
            root, com = self._ahead["root"], self._ahead["com"]
            if len(stale):
                fresh = aligned_root(R, rows[stale], self.yaw[stale], self.offset[stale])
                root, com = copy(root), copy(com)
                root[stale], com[stale] = fresh["root"], fresh["com"]
        local = R.local[rows]
        local[:, 0] = root
        return {"local": local, "ends": R.ends[rows], "com": com, "qvel": R.qvel[rows]}

    # --- checkpoints (``BatchEnv``'s, and the cached reference frame) -----------------------

    def _snapshot_extra(self) -> dict[str, np.ndarray]:
        return {f"ahead.{k}": np.array(self._host(v)) for k, v in self._ahead.items()}

    def _restore_extra(self, arrays: dict[str, np.ndarray]) -> None:
        self._ahead = {k[6:]: self._array(v.copy()) for k, v in arrays.items() if k.startswith("ahead.")}
        if set(self._ahead) != {"root", "com"}:  # a snapshot of an older cache: recompute it
            self._ahead_rows[:] = -1

    # --- the API ----------------------------------------------------------------------------

    def observe(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(state (N, S), goal (N, 2S)) of every environment now (``reset`` returns it)."""
        if not (isinstance(ids, slice) and ids == slice(None)):
            raise ValueError("ImitationEnv observes all its environments at once")
        return self._features(self._bodies(), self._rows(), self.yaw, self.offset)

    def reset_to(self, clips, frames) -> tuple[np.ndarray, np.ndarray]:
        """Reset every environment to a given start: environment i in clip ``clips[i]`` (index
        into the corpus) at frame ``frames[i]`` (control steps; at most length - 4, so that a
        step and its goal follow). Later resets (after a fall or a clip's end) draw as usual."""
        clips = np.asarray(clips, dtype=np.int64).reshape(self.num_envs)
        frames = np.asarray(frames, dtype=np.int64).reshape(self.num_envs)
        if ((clips < 0) | (clips >= self.ref.num_clips)).any():
            raise ValueError(f"clip indices must lie in 0 .. {self.ref.num_clips - 1}, got {clips.tolist()}")
        last = self.ref.length[clips] - 4
        if ((frames < 0) | (frames > last)).any():
            bad = int(np.flatnonzero((frames < 0) | (frames > last))[0])
            raise ValueError(f"frame {int(frames[bad])} of clip {self.ref.names[clips[bad]]!r}: starts must lie in "
                             f"0 .. {int(last[bad])}")
        self._reset_envs(np.arange(self.num_envs), (clips, frames))
        return self.observe()

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu): the default pose plus the action times
        ``action_scale`` times each joint's reach (MuJoCo clamps targets to the range)."""
        return self.pd.targets(actions)

    def reference_qpos(self, ahead: int = 0) -> np.ndarray:
        """(N, nq) the reference's coordinates ``ahead`` control steps after each environment's
        current frame, as in its clip (not aligned to the environment's world)."""
        return self._ref.qpos[self._rows(ahead)]

    def actions_for(self, targets: np.ndarray) -> np.ndarray:
        """The actions (N, nu) that ``targets`` gives these PD targets (inverse of ``targets``)."""
        return self.pd.actions(targets)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every environment one control step. Returns (state, goal, reward (N,),
        terminated (N,), truncated (N,), info) with info holding each reward term (N,),
        ``final_state``/``final_goal``/``done`` for finished environments and ``errors`` (per
        simulation messages: MuJoCo failures, non-finite actions)."""
        actions, errors = self._checked_actions(actions)
        self._step_physics(self.targets(actions), errors)
        self._fresh[:] = False
        self._advance_reference()
        return self._finish(errors)

    def step_kinematic(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """``step`` with the physics replaced by the reference: every character is put in its
        reference's next state (a replay, to check features and rewards, or to visualise)."""
        self._advance_reference()
        qpos, qvel = aligned_state(self._ref, self._rows(), self.yaw, self.offset, self._free_qpos, self._free_qvel)
        failed = self.sim.set_state(np.arange(self.num_envs), qpos, qvel)
        self._fresh[:] = False
        return self._finish({int(i): f"MuJoCo: {m}" for i, m in zip(failed.ids, failed.messages)})

    def _advance_reference(self) -> None:
        self.frame += 1
        self.steps += 1
        R = self._ref
        self._wrap(self._nonzero(R.loop[self.clip] & (self.frame + 3 >= R.length[self.clip])))
        if self.config.switch_prob > 0:
            self._switch(self._array(np.flatnonzero(self.rng.random(self.num_envs) < self.config.switch_prob)))

    def _finish(self, errors: dict[int, str]):
        bodies, rows = self._bodies(), self._rows()
        reference = self._reference_now(rows)
        terms = imitation_reward(self.config.reward, bodies, reference, self._parents, self._end_effectors,
                                 self._vel_dofs)
        failed_now = self._failures(errors)
        terminated = self.sim.ground_contact() | failed_now
        # The last frame with a goal (two frames ahead) ends the episode.
        truncated = ~terminated & ((self.frame + 3 >= self._ref.length[self.clip]) | (self.steps >= self._max_steps))
        reward = namespace(terminated).where(failed_now, 0.0, terms.pop("reward"))
        done = self._nonzero(terminated | truncated)
        info: dict = dict(terms)
        info["errors"] = errors
        if len(done) == 0:
            state, goal = self._features(bodies, rows, self.yaw, self.offset)
            return state, goal, reward, terminated, truncated, info
        # ``BatchEnv._autoreset``, in one pass: finished environments' last observation and their
        # first after the reset come out of one feature pass, the pre-reset bodies stacked after everyone's post-reset ones.
        final = {k: v[done] for k, v in bodies.items()}
        final_rows, final_yaw, final_offset = rows[done], self.yaw[done], self.offset[done]
        self._reset_envs(done)
        bodies = self._bodies(stepped=bodies)
        xp = namespace(rows)
        both = {k: xp.concatenate([bodies[k], final[k]]) for k in ("xpos", "xquat", "linvel", "angvel")}
        state, goal = self._features(both, xp.concatenate([self._rows(), final_rows]),
                                     xp.concatenate([self.yaw, final_yaw]), xp.concatenate([self.offset, final_offset]))
        n = self.num_envs
        info["final_state"], info["final_goal"], info["done"] = state[n:], goal[n:], done
        return state[:n], goal[:n], reward, terminated, truncated, info
