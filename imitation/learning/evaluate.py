"""Evaluating a trained policy on its task, next to a random-action policy.

``load_run`` rebuilds a run's policy and observation normalisers from its checkpoint;
``load_primitive_set`` a primitive set's policy on its pre-training task (its primitives under
the gating network they were pre-trained with); ``evaluate`` plays whole episodes (deterministic actions: the policy's mean) on the batch env and
reports the mean reward per step, each reward term, the mean episode length and the fall rate
(the fraction of episodes that end by a fall rather than at a clip's end or the time limit) on
any task's batch env.
"""
from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from imitation.envs import tasks
from motion import characters

from . import policies
from .checkpoints import prefixed, read_checkpoint
from .config import PPOConfig
from .normalizers import RunningNorm
from .ppo import diagnostic_values, reward_terms
from .run_folder import RunFolder

Actor = Callable[[np.ndarray, np.ndarray], np.ndarray]


def load_run(run_dir: str | Path) -> tuple[Actor, dict]:
    """The deterministic actor (state (N, S), goal (N, G)) -> actions (N, A) of a run's last
    checkpoint, and the checkpoint's metadata (character, config, ...)."""
    path = RunFolder(run_dir).checkpoint
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint (is {run_dir} a `primo pretrain` run folder?)")
    tensors, meta = read_checkpoint(path)
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    cfg = PPOConfig(**{k: v for k, v in meta["config"].items() if k in fields})
    state_norm = RunningNorm.from_tensors(tensors, "state_norm.", cfg.obs_clip)
    goal_norm = RunningNorm.from_tensors(tensors, "goal_norm.", cfg.obs_clip)
    action_size = characters.load(meta["character"]).action_size
    policy = policies.build(cfg.policy, state_norm.mean.shape[0], goal_norm.mean.shape[0], action_size,
                            **cfg.policy_options)
    policy.load_state_dict(prefixed(tensors, "policy."))
    # Every checkpoint names its task; the character's pre-training task stands in where one does not.
    return deterministic_actor(policy, state_norm, goal_norm), {**meta, "task": meta.get("task") or
                                                                tasks.pretraining_task(meta["character"])}


def load_primitive_set(path: str | Path) -> tuple[Actor, dict]:
    """The deterministic actor of a primitive set (folder or bundled name) on its pre-training
    task: its primitives composed by the gating network they were pre-trained with. Returns the
    actor and the set's manifest."""
    from .primitive_set import composed_policy, load_pretrain_gating, model_of, read_manifest
    manifest = read_manifest(path)
    if model_of(manifest)[0] == "hierarchical" and manifest["k"] > 1:
        raise ValueError(f"{path}: a hierarchical set's primitives were each pre-trained on their own clips, with "
                         "no gating: evaluate one with `primo eval --run RUN/primitive_I --clips ITS_CLIPS`")
    gating = load_pretrain_gating(path)
    goal_norm = RunningNorm.from_tensors(gating, "goal_norm.")
    policy, state_norm, manifest = composed_policy(path, goal_norm.mean.shape[0], gating=gating, pretraining=True)
    return deterministic_actor(policy, state_norm, goal_norm), manifest


def deterministic_actor(policy: torch.nn.Module, state_norm: RunningNorm, goal_norm: RunningNorm) -> Actor:
    """The policy's mean action, clamped to [-1, 1], for raw (unnormalised) observations. For a
    model that holds a choice across steps (``held_choice``) the actor keeps each environment's
    memory (the most probable choice, held as in training) and has ``after_step(done)``, which
    the caller calls after every env step with the episodes that ended, and ``reset()``, after
    resetting the env."""
    policy.eval()
    if getattr(policy, "memory_size", 0):
        return held_choice_actor(policy, state_norm, goal_norm)

    @torch.no_grad()
    def act(state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        dist = policy(state_norm(torch.from_numpy(state)), goal_norm(torch.from_numpy(goal)))
        return dist.mean.clamp(-1.0, 1.0).numpy()

    return act


def held_choice_actor(policy: torch.nn.Module, state_norm: RunningNorm, goal_norm: RunningNorm) -> Actor:
    """``deterministic_actor`` of a held-choice model: ``mode`` of its distribution given the
    memory, which ``act.after_step(done)`` advances."""
    kept: dict = {"memory": None, "sample": None}

    @torch.no_grad()
    def act(state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        if kept["memory"] is None or len(kept["memory"]) != len(state):
            kept["memory"] = policy.initial_memory(len(state))
        kept["sample"] = policy(state_norm(torch.from_numpy(state)), goal_norm(torch.from_numpy(goal)), None,
                                kept["memory"]).mode()
        return kept["sample"][:, :-policy.sample_extra].clamp(-1.0, 1.0).numpy()

    def after_step(done: np.ndarray) -> None:
        kept["memory"] = policy.next_memory(kept["memory"], kept["sample"], torch.from_numpy(np.asarray(done)))

    act.after_step = after_step
    act.reset = lambda: kept.update(memory=None, sample=None)   # every environment at an episode's start
    return act


def random_actor(action_size: int, seed: int) -> Actor:
    """Uniform actions in [-1, 1]: the untrained baseline measured alongside."""
    rng = np.random.default_rng(seed)
    return lambda state, goal: rng.uniform(-1.0, 1.0, (len(state), action_size))


@contextlib.contextmanager
def inference_threads():
    """Torch on one thread while the env steps, as in the PPO loop's collection: its idle threads
    spin-wait after each small product and take the cores from the physics (measured: an MCP
    actor on 2 heading envs, 2 loaded cores, 21.6 ms a step on 2 threads, 2.7 ms on 1)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@inference_threads()
def evaluate(env, actor: Actor, episodes: int, record: bool = False) -> dict:
    """Play until ``episodes`` episodes have finished. Returns mean_reward_per_step,
    mean_episode_length (control steps), fall_rate, terms (each reward term per step),
    diagnostics (the env's other figures per step, e.g. a speed), episodes, and with ``record``
    the qpos (F, nq) of environment 0's first episode, for rendering."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    state, goal = env.reset()
    getattr(actor, "reset", lambda: None)()   # a held-choice actor's memory: episodes start anew
    lengths = np.zeros(env.num_envs, dtype=np.int64)
    rewards, terms, diagnostics, finished, falls = [], {}, {}, [], 0
    names = getattr(env, "diagnostics", ())
    frames, recording = [np.array(env.sim.qpos[0])], record
    after_step = getattr(actor, "after_step", None)   # a held-choice actor's memory
    while len(finished) < episodes:
        state, goal, reward, terminated, truncated, info = env.step(actor(state, goal))
        if after_step:
            after_step(terminated | truncated)
        rewards.append(reward)
        for k, v in reward_terms(info, env.num_envs, names).items():
            terms.setdefault(k, []).append(v)
        for k, v in diagnostic_values(info, names).items():
            diagnostics.setdefault(k, []).append(v)
        lengths += 1
        done = terminated | truncated
        if recording:
            if done[0]:
                recording = False
            else:
                frames.append(np.array(env.sim.qpos[0]))
        for i in np.flatnonzero(done):
            finished.append(int(lengths[i]))
            falls += int(terminated[i])
        lengths[done] = 0
    out = {"mean_reward_per_step": float(np.mean(rewards)), "mean_episode_length": float(np.mean(finished)),
           "fall_rate": falls / len(finished), "terms": {k: float(np.mean(v)) for k, v in terms.items()},
           "diagnostics": {k: float(np.mean(v)) for k, v in diagnostics.items()},
           "episodes": len(finished)}
    if record:
        out["qpos"] = np.stack(frames)
    return out


@inference_threads()
def track_clips(env, actor: Actor) -> list[dict]:
    """Each clip of an ``ImitationEnv``'s corpus played once from its first frame by ``actor``
    (environment i plays clip i; the env needs num_envs == number of clips). Returns per clip:
    clip (its source), seconds tracked, clip_seconds (the playable length of one pass), loop
    (a cyclic clip, played on until the time limit), and fell (whether the episode ended by a
    fall rather than at the clip's end or the time limit), and reward: the mean imitation reward
    per control step over the steps tracked (in [0, 1])."""
    n = env.ref.num_clips
    if env.num_envs != n:
        raise ValueError(f"track_clips needs one environment per clip ({n}), the env has {env.num_envs}")
    state, goal = env.reset_to(np.arange(n), np.zeros(n, dtype=np.int64))
    getattr(actor, "reset", lambda: None)()
    steps, fell, running = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool), np.ones(n, dtype=bool)
    total = np.zeros(n)
    after_step = getattr(actor, "after_step", None)
    while running.any():
        state, goal, reward, terminated, truncated, _ = env.step(actor(state, goal))
        if after_step:
            after_step(terminated | truncated)
        steps += running
        total += np.where(running, reward, 0.0)
        fell |= running & terminated
        running &= ~(terminated | truncated)
    hz = env.sim.control_hz
    return [{"clip": str(env.ref.names[i]), "seconds": float(steps[i] / hz),
             "clip_seconds": float((env.ref.length[i] - 3) / hz), "loop": bool(env.ref.loop[i]),
             "fell": bool(fell[i]), "reward": float(total[i] / max(steps[i], 1))} for i in range(n)]
