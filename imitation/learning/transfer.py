"""Transfer training: a new gating network over frozen pre-trained primitives, on a transfer task.

``train_transfer`` builds the task's batch env (``tasks``), the primitive set's model (MCP, MOE,
latent, finetune: ``policies``) whose ``primitive_*`` part and state normaliser come from the set,
and a fresh ``gate_*`` part (MCP's or MOE's gating network, the latent model's encoder
q'(w | s, g), finetune's injected goal inputs; the task's goal as its input) and value function,
then runs the PPO loop (``ppo.run_ppo``). In mode ``"gating"`` the primitives are frozen: they
take no gradient, have no optimiser state and stay bit-identical; in ``"gating+primitives"`` they
are fine-tuned too (finetune's only mode). The state normaliser stays the set's in both
modes (the primitives were trained on its scaling). The result is an artifact folder,
``out_dir/gating/``: ``gating.safetensors`` (the gating network ``gate_*`` and the goal
normaliser ``goal_norm.*``), ``primitives.safetensors`` in mode gating+primitives (the tuned
primitives and the state normaliser), and ``manifest.json`` (task, character, mode, sizes, the
primitive set it was trained over with its SHA-256, the budget, the final metrics).

``transfer_request.validate_request`` checks a request first, without building anything heavy.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Callable

import torch

from primo.files import atomic_write_bytes, atomic_write_text

from imitation.envs import tasks

from . import primitive_set as psets
from .checkpoints import cpu_copy, read_checkpoint
from .evaluate import deterministic_actor, evaluate, random_actor
from .normalizers import RunningNorm
from .ppo import learner_device, physics_device, run_ppo
from .transfer_request import DEFAULT_PRESET, MODES, FieldError, transfer_config, validate_request  # noqa: F401
from .run_folder import GATING_MANIFEST, GATING_PRIMITIVES, GATING_WEIGHTS, RunFolder

GATING_FORMAT = 1


def train_transfer(task: str, primitive_set: str | Path, out_dir: str | Path, *, mode: str = "gating",
                   budget: int, seed: int = 0, preset: str = DEFAULT_PRESET, overrides: dict | None = None,
                   resume: bool = False, progress: bool = False,
                   on_iteration: Callable[[dict], bool | None] | None = None, backend: str = "native",
                   device: str = "cpu", start: str = "default") -> dict:
    """Train a gating network for ``task`` over the primitive set (folder or bundled name) for
    ``budget`` environment steps into ``out_dir`` (checkpoint.safetensors, metrics.csv,
    learning_curve.png, tensorboard/, and on success the artifact ``gating/``). ``on_iteration``
    as in ``ppo.run_ppo`` (return True to stop at the iteration boundary, with a checkpoint).
    ``start``: where episodes start in training, "default" (the task's standing pose) or
    "reference" (reference states of the set's pre-training corpus, ``TransferConfig.start``);
    evaluation always starts as the task defines. ``backend``: the env's physics; ``device``: where
    the learner runs and the warp backend's physics (as for ``pretrain``). Returns samples,
    reward, episode_length, stopped, and the paths (artifact None if stopped)."""
    manifest = validate_request(task, primitive_set, mode, budget, preset, overrides, seed, start)
    learner_device(device)  # a device torch cannot use is refused before the env is built
    folder = Path(manifest["path"])
    cfg = transfer_config(preset, overrides, budget, seed, manifest)
    run_folder = RunFolder(out_dir)
    checkpoint = run_folder.checkpoint
    env_config = start_config(task, start, manifest["corpus"])
    meta = {"character": manifest["character"], "task": task, "mode": mode,
            "primitive_set": str(folder), "primitive_set_sha256": weights_sha256(folder), "start": start}
    if resume and checkpoint.exists():
        _, saved = read_checkpoint(checkpoint)
        for key in ("mode", "primitive_set_sha256", "start"):
            recorded = saved.get(key, "default" if key == "start" else None)  # runs before start had the default
            if recorded != meta[key]:
                raise ValueError(f"{checkpoint}: {key} is {recorded!r} in the checkpoint, {meta[key]!r} now")
    env = tasks.make(task, manifest["character"], cfg.num_envs, seed, config=env_config, backend=backend,
                     device=physics_device(backend, device))
    if env.state_size != manifest["state_size"] or env.action_size != manifest["action_size"]:
        raise FieldError("primitive_set", f"the set's state/action sizes ({manifest['state_size']}, "
                                          f"{manifest['action_size']}) are not the task's ({env.state_size}, "
                                          f"{env.action_size})")
    torch.manual_seed(seed)
    policy, state_norm, _ = psets.composed_policy(folder, env.goal_size)
    if mode == "gating":
        for name, p in policy.named_parameters():
            if name.startswith("primitive_"):
                p.requires_grad_(False)
    goal_norm = RunningNorm(env.goal_size, cfg.obs_clip)
    report = None if on_iteration is None else (lambda row: on_iteration(task_figures(row)))
    run = run_ppo(env, policy, cfg, run_folder.path, state_norm=state_norm, goal_norm=goal_norm, meta=meta, resume=resume,
                  progress=progress, update_state_norm=False, on_iteration=report, device=device)
    final = task_figures(run["rows"][-1]) if run["rows"] else {}
    artifact = None
    if not run["stopped"]:
        artifact = export_gating(policy, goal_norm, state_norm, run_folder.gating, {
            "task": task, "character": manifest["character"], "mode": mode, "k": manifest["k"],
            "policy": cfg.policy, "policy_options": cfg.policy_options,
            "state_size": env.state_size, "goal_size": env.goal_size, "action_size": env.action_size,
            "primitive_set": {"path": str(folder), "name": folder.name, "sha256": meta["primitive_set_sha256"]},
            "budget": budget, "samples": run["samples"], "seed": seed, "preset": preset, "start": start,
            "overrides": overrides or {}, "final_metrics": final})
    return {"samples": run["samples"], "reward": final.get("reward"), "episode_length": final.get("episode_length"),
            "stopped": run["stopped"], "checkpoint": str(checkpoint), "metrics": str(run_folder.metrics),
            "learning_curve": str(run_folder.learning_curve), "artifact": str(artifact) if artifact else None}


def start_config(task: str, start: str, corpus: list[str]):
    """The task's config for training episodes that start as ``start`` says: None (the task's
    default config) for "default"; for "reference", its reference states of ``corpus`` (the
    set's clips, found and checked by ``validate_request``)."""
    if start == "default":
        return None
    return dataclasses.replace(tasks.get(task).default_config(), start=start, clips=tuple(corpus))


def task_figures(row: dict) -> dict:
    """A metrics row with ``reward`` the task's mean reward per step in [0, 1]: the training
    reward itself, or where a task trains on another scale (the holdout Ant's Ant-v3 reward) its
    ``normalized_reward`` diagnostic, the training reward then kept as ``training_reward``."""
    if "normalized_reward" not in row:
        return row
    return {**row, "reward": row["normalized_reward"], "training_reward": row["reward"]}


def weights_sha256(folder: Path) -> str:
    """SHA-256 of a primitive set's weights file: what a gating network was trained over."""
    return hashlib.sha256((folder / psets.WEIGHTS).read_bytes()).hexdigest()


def export_gating(policy, goal_norm: RunningNorm, state_norm: RunningNorm, out: Path, info: dict) -> Path:
    """Write the artifact folder: gating.safetensors, primitives.safetensors in mode
    gating+primitives, manifest.json. Returns the folder."""
    from safetensors.torch import save
    out.mkdir(parents=True, exist_ok=True)
    params = dict(policy.named_parameters())
    gating = {n: cpu_copy(p) for n, p in params.items() if n.startswith("gate_")}
    gating.update({f"goal_norm.{k}": cpu_copy(v) for k, v in goal_norm.state_dict().items()})
    files = {"gating": GATING_WEIGHTS, "primitives": None}
    if info["mode"] == "gating+primitives":
        tuned = {n: cpu_copy(p) for n, p in params.items() if n.startswith("primitive_")}
        tuned.update({f"state_norm.{k}": cpu_copy(v) for k, v in state_norm.state_dict().items()})
        atomic_write_bytes(out / GATING_PRIMITIVES, save(tuned))
        files["primitives"] = GATING_PRIMITIVES
    atomic_write_bytes(out / GATING_WEIGHTS, save(gating, metadata={"format_version": str(GATING_FORMAT)}))
    manifest = {"format": "primo.gating", "format_version": GATING_FORMAT, **info, "files": files}
    atomic_write_text(out / GATING_MANIFEST, json.dumps(psets.json_safe(manifest), indent=2) + "\n")
    return out


def load_gating(artifact: str | Path, primitive_set: str | Path | None = None):
    """The deterministic actor (state (N, S), goal (N, G)) -> actions (N, A) of a gating artifact
    and its manifest. The primitives are the artifact's own (mode gating+primitives) or those of
    ``primitive_set`` (default: the set named in the manifest, its path or bundled name), whose
    weights must hash to the manifest's SHA-256."""
    from safetensors.torch import load_file
    folder = Path(artifact)
    manifest_path = folder / GATING_MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{manifest_path}: not a gating artifact manifest ({e})") from None
    if manifest.get("format") != "primo.gating" or manifest.get("format_version") != GATING_FORMAT:
        raise ValueError(f"{manifest_path}: not a primo gating artifact of format {GATING_FORMAT}")
    gating = load_file(str(folder / GATING_WEIGHTS))
    if manifest["files"].get("primitives"):
        tuned = load_file(str(folder / GATING_PRIMITIVES))
        name, options = psets.model_of(manifest)
        policy, state_norm = psets.model_policy(name, options, manifest, manifest["goal_size"], tuned, gating,
                                                where=str(folder))
    else:
        wanted = manifest["primitive_set"]
        candidates = [primitive_set] if primitive_set is not None else [wanted["path"], wanted["name"]]
        set_folder = None
        for c in candidates:
            try:
                set_folder = psets.resolve(c)
                break
            except ValueError:
                continue
        if set_folder is None:
            raise ValueError(f"{manifest_path}: its primitive set {wanted['name']!r} ({wanted['path']}) is not "
                             "here: pass the set it was trained over")
        if weights_sha256(set_folder) != wanted["sha256"]:
            raise ValueError(f"{set_folder}: not the primitive set this gating network was trained over "
                             f"(SHA-256 differs from {manifest_path})")
        policy, state_norm, _ = psets.composed_policy(set_folder, manifest["goal_size"], gating=gating)
    return deterministic_actor(policy, state_norm, RunningNorm.from_tensors(gating, "goal_norm.")), manifest


def evaluate_gating(artifact: str | Path, episodes: int = 16, num_envs: int = 8, seed: int = 0,
                    primitive_set: str | Path | None = None, random_baseline: bool = False) -> dict:
    """Play ``episodes`` episodes of the artifact's task with its policy (deterministic). Returns
    ``evaluate.evaluate``'s figures; with ``random_baseline`` also ``random``: the same figures
    for uniform random actions."""
    act, manifest = load_gating(artifact, primitive_set)
    env = tasks.make(manifest["task"], manifest["character"], num_envs, seed)
    report = per_step_in_unit_range(evaluate(env, act, episodes))
    if random_baseline:
        env = tasks.make(manifest["task"], manifest["character"], num_envs, seed)
        report["random"] = per_step_in_unit_range(evaluate(env, random_actor(env.action_size, seed), episodes))
    return report


def per_step_in_unit_range(report: dict) -> dict:
    """``evaluate``'s figures with mean_reward_per_step in [0, 1], as ``task_figures`` does."""
    if "normalized_reward" not in report["diagnostics"]:
        return report
    return {**report, "mean_reward_per_step": report["diagnostics"]["normalized_reward"],
            "training_reward_per_step": report["mean_reward_per_step"]}
