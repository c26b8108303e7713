"""Pre-training: PPO (``ppo.run_ppo``) of MCP (or another of ``policies``' models) on a
character's pre-training task (imitation of a clip corpus; the Ant's direction task), then the
model's ``primitive_*`` part exported into the run folder's ``primitives/`` (``primitive_set``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

from imitation.envs import tasks
from motion.formats import content_sha256

from . import policies
from .config import PPOConfig
from .normalizers import RunningNorm
from .ppo import run_ppo
from .primitive_set import MODELS, export_primitives
from .run_folder import RunFolder


def file_hashes(clips: list) -> list[dict]:
    """Each clip file's content hash (``motion.formats.content_sha256``: its numbers rounded, so
    that the same corpus regenerated on another CPU keeps its hashes)."""
    return [{"file": str(c), "content_sha256": content_sha256(c)} for c in clips]


def pretrain(character: str, clips: list, config: PPOConfig, out_dir: str | Path, resume: bool = False,
             progress: bool = True, env_config=None, on_iteration: Callable[[dict], bool | None] | None = None,
             backend: str = "native", device: str = "cpu", task: str | None = None,
             licence: str | None = None) -> dict:
    """Pre-train ``config.policy`` on ``character`` for ``config.budget`` samples on the
    character's pre-training task (``tasks.pretraining_task``: imitation of ``clips``; the
    direction task for the Ant, without clips), ``env_config`` that task's config (None: its
    default). ``task``: another task of the registry instead (a transfer task, for the Scratch
    baseline, which learns each transfer task from scratch; ``clips`` then only if it takes them).
    Writes into the run folder ``out_dir`` (``RunFolder``: checkpoint, metrics,
    learning curve, tensorboard/) and, for a model that pre-trains a primitive set
    (``primitive_set.MODELS``: mcp, moe, latent, finetune), the set ``primitives/`` with the rest
    of the pre-trained policy beside it; ``licence``: the terms its weights are under, for its
    manifest (weights inherit the terms of the motion they learnt from). ``backend``/``device``: the env's physics
    (``physics.BACKENDS``; the learner stays on the CPU). Returns the final metrics row plus paths."""
    cfg = config.validate()
    run_folder = RunFolder(out_dir)
    task = task or tasks.pretraining_task(character)
    env = tasks.make(task, character, cfg.num_envs, cfg.seed, clips=clips, config=env_config, backend=backend,
                     device=device)
    torch.manual_seed(cfg.seed)
    policy = policies.build(cfg.policy, env.state_size, env.goal_size, env.action_size, **cfg.policy_options)
    state_norm = RunningNorm(env.state_size, cfg.obs_clip)
    goal_norm = RunningNorm(env.goal_size, cfg.obs_clip)
    run = run_ppo(env, policy, cfg, run_folder.path, state_norm=state_norm, goal_norm=goal_norm,
                  meta={"character": character, "task": task, "clips": [str(c) for c in clips]},
                  resume=resume, progress=progress, on_iteration=on_iteration)
    final = run["rows"][-1] if run["rows"] else {}
    info = {"character": character, "task": task, "policy": cfg.policy, "policy_options": cfg.policy_options,
            "state_size": env.state_size, "goal_size": env.goal_size, "action_size": env.action_size,
            "clips": file_hashes([c for c in clips if isinstance(c, (str, Path))]),
            "budget": cfg.budget, "samples": run["samples"], "final_metrics": final, "licence": licence}
    exported = None
    if cfg.policy in MODELS and not run["stopped"]:
        exported = export_primitives(policy, state_norm, info, run_folder.primitives, goal_norm=goal_norm)
    return {**final, "samples": run["samples"], "iteration": run["iteration"], "stopped": run["stopped"],
            "checkpoint": str(run_folder.checkpoint), "metrics": str(run_folder.metrics),
            "learning_curve": str(run_folder.learning_curve), "primitives": str(exported) if exported else None}
