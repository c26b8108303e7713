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
from .checkpoints import read_checkpoint_meta
from .config import PPOConfig
from .normalizers import RunningNorm
from .ppo import learner_device, physics_device, run_ppo
from .primitive_set import MODELS, export_primitives
from .run_folder import RunFolder


def file_hashes(clips: list) -> list[dict]:
    """Each clip file's content hash (``motion.formats.content_sha256``: its numbers rounded, so
    that the same corpus regenerated on another CPU keeps its hashes)."""
    return [{"file": str(c), "content_sha256": content_sha256(c)} for c in clips]


def initial_model(path: str | Path, character: str, config: PPOConfig, env) -> tuple:
    """(policy, state normaliser, goal normaliser, provenance) to go on pre-training from the
    primitive set at ``path`` (a folder or bundled name) with its pre-training gating network:
    e.g. the set trained on primo's synthetic walks, on real motion capture. Its normalisers go
    on adapting as in any run; the value network is fresh (seeded by the caller). The set must be
    of ``character``, of the model and options ``config`` trains, and fit ``env``'s sizes; a
    mismatch is a ValueError naming the field. Provenance: the set's path, weights' SHA-256 and
    licence (the terms the new weights inherit)."""
    from .primitive_set import load_pretrain_gating, load_primitives, model_of, model_policy

    tensors, manifest = load_primitives(path, character=character, state_size=env.state_size,
                                        action_size=env.action_size)
    name, options = model_of(manifest)
    if (name, options) != (config.policy, config.policy_options):
        raise ValueError(f"init {path}: a {name} set with options {options}; the preset trains {config.policy} "
                         f"with {config.policy_options}")
    if manifest.get("goal_size") != env.goal_size:
        raise ValueError(f"init {path}: goal_size {manifest.get('goal_size')} in its manifest, the task's is "
                         f"{env.goal_size}")
    gating = load_pretrain_gating(path)
    policy, _ = model_policy(name, options, manifest, env.goal_size, tensors, gating, where=f"init {path}")
    state_norm = RunningNorm.from_tensors(tensors, "state_norm.", config.obs_clip)
    goal_norm = RunningNorm.from_tensors(gating, "goal_norm.", config.obs_clip)
    return policy, state_norm, goal_norm, {"set": str(path), "sha256": manifest["sha256"],
                                           "licence": manifest.get("licence")}


def derived_licence(licence: str | None, start: dict | None) -> str | None:
    """The ``licence`` a set's manifest states: ``licence`` as given; when none is given but the
    run started from a set whose terms are stated (``start``: ``initial_model``'s provenance),
    those terms, said to be inherited, since the new weights derive from that set's (the terms of
    the run's own clips stay unstated: only the trainer knows them)."""
    if licence is not None or not start or not start.get("licence"):
        return licence
    return (f"not stated for this run's own clips (--licence); initialised from the set {start['set']}, "
            f"whose weights are under: {start['licence']}")


def pretrain(character: str, clips: list, config: PPOConfig, out_dir: str | Path, resume: bool = False,
             progress: bool = True, env_config=None, on_iteration: Callable[[dict], bool | None] | None = None,
             backend: str = "native", device: str = "cpu", task: str | None = None,
             licence: str | None = None, init: str | Path | None = None) -> dict:
    """Pre-train ``config.policy`` on ``character`` for ``config.budget`` samples on the
    character's pre-training task (``tasks.pretraining_task``: imitation of ``clips``; the
    direction task for the Ant, without clips), ``env_config`` that task's config (None: its
    default). ``task``: another task of the registry instead (a transfer task, for the Scratch
    baseline, which learns each transfer task from scratch; ``clips`` then only if it takes them).
    Writes into the run folder ``out_dir`` (``RunFolder``: checkpoint, metrics,
    learning curve, tensorboard/) and, for a model that pre-trains a primitive set
    (``primitive_set.MODELS``: mcp, moe, latent, finetune, hierarchical (one primitive: see
    ``hierarchical``), option_critic), the set ``primitives/`` with the rest
    of the pre-trained policy beside it; ``licence``: the terms its weights are under, for its
    manifest (weights inherit the terms of the motion they learnt from); ``init``: a primitive
    set to start from instead of fresh weights (``initial_model``; recorded in the checkpoint and
    the manifest as ``initialised_from``). ``backend``: the env's physics
    (``physics.BACKENDS``); ``device``: where the learner runs ("cpu", "cuda"; ``ppo.learner_device``)
    and the warp backend's physics (the native backend's runs on the CPU). Returns the final
    metrics row plus paths."""
    cfg = config.validate()
    learner_device(device)  # a device torch cannot use is refused before the env is built
    run_folder = RunFolder(out_dir)
    task = task or tasks.pretraining_task(character)
    env = tasks.make(task, character, cfg.num_envs, cfg.seed, clips=clips, config=env_config, backend=backend,
                     device=physics_device(backend, device))
    torch.manual_seed(cfg.seed)
    # A resumed run's weights come from its checkpoint, and so does where it started from.
    resuming = resume and run_folder.checkpoint.is_file()
    if init is not None and not resuming:
        policy, state_norm, goal_norm, start = initial_model(init, character, cfg, env)
    else:
        policy = policies.build(cfg.policy, env.state_size, env.goal_size, env.action_size, **cfg.policy_options)
        state_norm = RunningNorm(env.state_size, cfg.obs_clip)
        goal_norm = RunningNorm(env.goal_size, cfg.obs_clip)
        start = read_checkpoint_meta(run_folder.checkpoint).get("initialised_from") if resuming else None
    run = run_ppo(env, policy, cfg, run_folder.path, state_norm=state_norm, goal_norm=goal_norm,
                  meta={"character": character, "task": task, "clips": [str(c) for c in clips],
                        "initialised_from": start},
                  resume=resume, progress=progress, on_iteration=on_iteration, device=device)
    final = run["rows"][-1] if run["rows"] else {}
    info = {"character": character, "task": task, "policy": cfg.policy, "policy_options": cfg.policy_options,
            "state_size": env.state_size, "goal_size": env.goal_size, "action_size": env.action_size,
            "clips": file_hashes([c for c in clips if isinstance(c, (str, Path))]),
            "budget": cfg.budget, "samples": run["samples"], "final_metrics": final,
            "licence": derived_licence(licence, start),
            "initialised_from": start}
    exported = None
    if cfg.policy in MODELS and not run["stopped"]:
        exported = export_primitives(policy, state_norm, info, run_folder.primitives, goal_norm=goal_norm)
    return {**final, "samples": run["samples"], "iteration": run["iteration"], "stopped": run["stopped"],
            "checkpoint": str(run_folder.checkpoint), "metrics": str(run_folder.metrics),
            "learning_curve": str(run_folder.learning_curve), "primitives": str(exported) if exported else None}
