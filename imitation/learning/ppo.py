"""The PPO loop, CleanRL-style, over any task's batch env (``run_ppo``).

Per iteration it collects ``num_envs x steps_per_env`` samples with the batch env (no Gymnasium
wrapper), computes GAE(lambda) advantages and TD(lambda) returns (``advantages.gae``), updates
with the clipped PPO objective, logs a row of ``metrics.csv`` (rewritten with the learning curve
every ``LOG_FILES_EVERY_S`` and before each checkpoint) and TensorBoard scalars (``runlog``),
and checkpoints every ``checkpoint_every`` samples
(``checkpoints``). Checkpoints are written at iteration boundaries and hold everything the next
iteration depends on (parameters, optimiser state, normalisers, every RNG and the environments'
full state), so ``resume=True`` continues exactly as an uninterrupted run would. Ctrl-C writes
the last iteration boundary's checkpoint. Pre-training (``pretrain``) and transfer training
(``transfer``) both run it.

Models reach the loop through one contract (``policies``): a reparameterised model's noise
(``noise_size``) is drawn here and kept per sample; a model that holds a discrete choice across
steps (``held_choice``: the hierarchical model, the option-critic) has its memory carried per
environment, kept per sample and checkpointed; a model with its own update (``rollout_loss``:
the option-critic's, ``option_critic``) is trained by it instead of the clipped objective, on
the same minibatches plus each step's reward, fall and next observation, and its own critic
(``critic_prefixes``) takes the value step size.

The learner (policy, normalisers, rollout buffers, GAE, the update, the loop's generator) runs
on ``device`` ("cpu" or "cuda", ``learner_device``); observations cross from the env to it and
actions back as the env takes them: numpy arrays, or torch tensors on the env's device for an
env with ``torch_arrays`` (``base.BatchEnv``). Checkpoints hold CPU copies, so a run resumes or
is evaluated on either device; exactly (bit for bit) on the device it was checkpointed on, since
the generator's state is per device type (CPU: Mersenne Twister, CUDA: Philox) and so are the
kernels' roundings.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from imitation.envs.physics import DEVICES

from .advantages import gae
from .checkpoints import (CHECKPOINT_FORMAT, cpu_copy, env_state, load_optimizer, optimizer_tensors, prefixed,
                          read_checkpoint, restore_env, write_checkpoint)
from .config import PPOConfig
from .normalizers import RunningNorm
from .run_folder import RunFolder
from .runlog import UPDATE_STATS, TensorBoard, plot_learning_curve, read_metrics, write_metrics

#: metrics.csv and learning_curve.png are rewritten at most this often (and before every
#: checkpoint, and when the run ends): drawing the curve costs ~0.3 s of CPU (1.2-1.8 s on a
#: busy 2-core machine) and rewriting the CSV grows with the rows (~0.09 s at 5,000), against
#: iterations of about 1.5 s.
LOG_FILES_EVERY_S = 30.0


def learner_device(device: str | torch.device) -> torch.device:
    """The torch device of a learner on ``device`` ("cpu" or "cuda"); a name torch cannot use here
    is a ValueError that says why (torch built without CUDA, or no GPU visible to it)."""
    name = str(device)
    if name not in DEVICES:
        raise ValueError(f"unknown device {name!r}; known: {', '.join(DEVICES)}")
    if name == "cuda" and not torch.cuda.is_available():
        why = ("this torch is a CPU-only build" if torch.version.cuda is None
               else f"this torch (CUDA {torch.version.cuda}) finds no GPU or driver")
        raise ValueError(f"device 'cuda': torch {torch.__version__} sees no CUDA device ({why}); use device 'cpu'")
    return torch.device(name)


def physics_device(backend: str, device: str) -> str:
    """The device of the env's physics for a run on ``device``: the learner's, but for the native
    backend, whose physics runs on the CPU only (a native run on "cuda" has its learner there)."""
    return "cpu" if backend == "native" else device


def run_ppo(env, policy: nn.Module, cfg: PPOConfig, out: str | Path, *, state_norm: RunningNorm, goal_norm: RunningNorm,
            meta: dict, resume: bool = False, progress: bool = True, update_state_norm: bool = True,
            on_iteration: Callable[[dict], bool | None] | None = None, device: str = "cpu") -> dict:
    """The PPO loop over a batch env (any task of the registry) until ``cfg.budget`` samples,
    writing into the run folder ``out`` (``RunFolder``).

    Only parameters with ``requires_grad`` are optimised (frozen primitives stay bit-identical);
    ``update_state_norm=False`` keeps the state normaliser as given (frozen primitives expect
    theirs). ``meta`` (character, task, ...) goes into the checkpoint, and a resumed run must
    match it. ``on_iteration(row)`` is called after every iteration with its metrics row plus
    ``budget`` and ``eta_s``; returning True stops the run at that iteration boundary, with a
    checkpoint. ``device``: where the learner runs (``learner_device``); ``policy`` and the
    normalisers are moved there (in place). Returns rows, samples, iteration and stopped."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run_folder = RunFolder(out)
    ckpt_path, metrics_path, curve_path = run_folder.checkpoint, run_folder.metrics, run_folder.learning_curve
    if not resume and ckpt_path.exists():
        raise ValueError(f"{out} already holds a checkpoint: pass --resume to continue it, or choose another --out")
    if resume and not ckpt_path.exists():
        raise ValueError(f"{ckpt_path}: no checkpoint to resume")

    dev = learner_device(device)
    torch_env = getattr(env, "torch_arrays", False)
    policy.to(dev), state_norm.to(dev), goal_norm.to(dev)
    N, T = cfg.num_envs, cfg.steps_per_env
    # A reparameterised model's noise (policies: the latent model's), drawn here and kept with
    # each sample so that the update re-evaluates the very draw that chose the action.
    Z = getattr(policy, "noise_size", 0)
    # A model that holds a discrete choice across steps (held_choice: the hierarchical model's
    # primitive, the option-critic's option) carries a memory per environment, kept with each
    # sample; its samples have columns after the action (the choice) that the env does not take.
    M = getattr(policy, "memory_size", 0)
    W = env.action_size + getattr(policy, "sample_extra", 0)

    def act(s, g, noise, mem):
        return policy(s, g, noise, mem) if M else policy(s, g, noise)
    update_threads = torch.get_num_threads()
    # The critic's parameters take the value step size: V(s, g)'s, or a model's own critic (the
    # option-critic's Q_Omega). A model with ``rollout_loss`` has its own update instead of PPO's
    # (option_critic: Bacon et al.'s), called on minibatches that also hold each step's reward,
    # fall and next observation.
    critic = getattr(policy, "critic_prefixes", ("value_net",))
    own_loss = getattr(policy, "rollout_loss", None)
    value_params = [p for n, p in policy.named_parameters() if n.startswith(critic) and p.requires_grad]
    policy_params = [p for n, p in policy.named_parameters() if not n.startswith(critic) and p.requires_grad]

    def make_opt(params, lr):
        groups = [{"params": params}]   # a group, so that a model with nothing to train on one side may be empty
        if cfg.optimizer == "sgd":
            return torch.optim.SGD(groups, lr=lr, momentum=cfg.momentum)
        return torch.optim.Adam(groups, lr=lr, eps=1e-5)

    policy_opt, value_opt = make_opt(policy_params, cfg.policy_lr), make_opt(value_params, cfg.value_lr)
    gen = torch.Generator(device=dev).manual_seed(cfg.seed)
    iteration, samples = 0, 0
    episode_len = np.zeros(N, dtype=np.int64)
    rows: list[dict] = []

    if resume:
        tensors, saved = read_checkpoint(ckpt_path)
        for key in ("policy", "num_envs", "steps_per_env", "seed", "policy_options"):
            if saved["config"][key] != getattr(cfg, key):
                raise ValueError(f"{ckpt_path}: {key} is {saved['config'][key]!r} in the checkpoint, "
                                 f"{getattr(cfg, key)!r} now")
        for key in ("character", "task"):
            if saved.get(key, meta.get(key)) != meta.get(key):
                raise ValueError(f"{ckpt_path}: {key} is {saved.get(key)!r} in the checkpoint, {meta.get(key)!r} now")
        policy.load_state_dict(prefixed(tensors, "policy."))
        state_norm.load_state_dict(prefixed(tensors, "state_norm."))
        goal_norm.load_state_dict(prefixed(tensors, "goal_norm."))
        load_optimizer("policy_opt", policy_opt, tensors, saved["policy_opt"])
        load_optimizer("value_opt", value_opt, tensors, saved["value_opt"])
        if saved.get("generator_device", "cpu") == dev.type:
            gen.set_state(tensors["torch_generator"])
        else:  # another device's generator state: a stream of its own, seeded by where the run is
            warnings.warn(f"{ckpt_path}: checkpointed with the learner on {saved['generator_device']!r}, resumed on "
                          f"{dev.type!r}: the run continues, not bit for bit as it would have there", stacklevel=2)
            gen.manual_seed(cfg.seed + saved["iteration"])
        episode_len[:] = tensors["episode_len"].numpy()
        state, goal = restore_env(env, tensors, saved["env"])
        iteration, samples = saved["iteration"], saved["samples"]
        rows = [r for r in read_metrics(metrics_path) if r["samples"] <= samples]
    else:
        state, goal = env.reset(seed=cfg.seed)
    memory = None
    if M:
        memory = tensors["memory"].to(dev) if resume else policy.initial_memory(N, dev)

    def snapshot() -> tuple[dict, dict]:
        """Everything the next iteration depends on, copied now (an iteration boundary)."""
        tensors = {f"policy.{k}": cpu_copy(v) for k, v in policy.state_dict().items()}
        tensors.update({f"state_norm.{k}": cpu_copy(v) for k, v in state_norm.state_dict().items()})
        tensors.update({f"goal_norm.{k}": cpu_copy(v) for k, v in goal_norm.state_dict().items()})
        pt, pm = optimizer_tensors("policy_opt", policy_opt)
        vt, vm = optimizer_tensors("value_opt", value_opt)
        et, em = env_state(env, state, goal)
        tensors.update(pt), tensors.update(vt), tensors.update(et)
        tensors["torch_generator"] = gen.get_state()
        tensors["episode_len"] = torch.from_numpy(episode_len.copy())
        if M:
            tensors["memory"] = cpu_copy(memory)
        saved = {**meta, "format": CHECKPOINT_FORMAT, "iteration": iteration, "samples": samples,
                 "config": dataclasses.asdict(cfg), "policy_opt": pm, "value_opt": vm, "env": em}
        if dev.type != "cpu":  # absent: a CPU generator's state (every run before the learner moved)
            saved["generator_device"] = dev.type
        return tensors, saved

    def on_learner(x) -> torch.Tensor:
        """An env's array on the learner's device (on the CPU, numpy's memory shared)."""
        return torch.as_tensor(x, device=dev)

    def to_env(action: torch.Tensor):
        """Actions as the env takes them: numpy on the host, or tensors on its device."""
        return action.to(env.device) if torch_env else action.cpu().numpy()

    def stacked(arrays: list) -> torch.Tensor:
        """Observation rows of several steps (numpy or torch) as one tensor on the learner."""
        return torch.cat([on_learner(a) for a in arrays])

    def obs(s, g) -> tuple[torch.Tensor, torch.Tensor]:
        return state_norm(on_learner(s)), goal_norm(on_learner(g))

    written = {"rows": len(rows), "at": -math.inf}

    def write_log_files() -> None:
        """metrics.csv and learning_curve.png, if rows came since they were last written."""
        if len(rows) != written["rows"]:
            write_metrics(metrics_path, rows)
            plot_learning_curve(curve_path, rows)
        written.update(rows=len(rows), at=time.perf_counter())

    total_iters = math.ceil(cfg.budget / cfg.batch_size)
    diagnostic_names = getattr(env, "diagnostics", ())
    bar = tqdm(total=total_iters * cfg.batch_size, initial=samples, unit="samples", unit_scale=True,
               disable=not progress, dynamic_ncols=True)
    board = TensorBoard(run_folder.tensorboard, rows)
    last = snapshot()
    next_ckpt = (samples // cfg.checkpoint_every + 1) * cfg.checkpoint_every
    stopped = False
    run_start, run_start_samples = time.perf_counter(), samples
    try:
        while iteration < total_iters:
            t0 = time.perf_counter()
            # --- collect T steps of N environments with the current policy ----------------
            b_s = torch.zeros(T, N, env.state_size, device=dev)
            b_g = torch.zeros(T, N, env.goal_size, device=dev)
            b_a = torch.zeros(T, N, W, device=dev)
            b_mem = torch.zeros(T, N, M, device=dev)
            b_noise = torch.zeros(T, N, Z, device=dev)
            b_logp, b_v, b_next_v, b_r = (torch.zeros(T, N, device=dev) for _ in range(4))
            b_term = torch.zeros(T, N, dtype=torch.bool, device=dev)
            b_done = torch.zeros(T, N, dtype=torch.bool, device=dev)
            raw_s, raw_g = [], []
            # Inference on one thread while MuJoCo's pool steps the physics: torch's idle
            # threads spin-wait after each small product and take the cores from the physics.
            torch.set_num_threads(1)
            terms: dict[str, float] = {}
            diagnostics: dict[str, float] = {}
            finished_lengths: list[int] = []
            finals: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
            for t in range(T):
                raw_s.append(on_learner(state)), raw_g.append(on_learner(goal))
                s, g = state_norm(raw_s[-1]), goal_norm(raw_g[-1])
                with torch.inference_mode():
                    noise = torch.randn(N, Z, generator=gen, device=dev) if Z else None
                    dist = act(s, g, noise, memory)
                    action = dist.sample(gen)
                    b_logp[t] = dist.log_prob(action)
                b_s[t], b_g[t], b_a[t] = s, g, action
                if Z:
                    b_noise[t] = noise
                if M:
                    b_mem[t] = memory
                state, goal, reward, terminated, truncated, info = env.step(to_env(action[:, :env.action_size]))
                b_r[t] = on_learner(reward)
                b_term[t], b_done[t] = on_learner(terminated), on_learner(terminated | truncated)
                if M:
                    memory = policy.next_memory(memory, action, b_done[t])
                for k, v in reward_terms(info, N, diagnostic_names).items():
                    terms[k] = terms.get(k, 0.0) + float(v.mean()) / T
                for k, v in diagnostic_values(info, diagnostic_names).items():
                    diagnostics[k] = diagnostics.get(k, 0.0) + float(v.mean()) / T
                episode_len += 1
                if "done" in info and len(info["done"]):
                    done = info["done"].cpu().numpy() if torch.is_tensor(info["done"]) else info["done"]
                    finished_lengths += episode_len[done].tolist()
                    episode_len[done] = 0
                    finals.append((t, done, info["final_state"], info["final_goal"]))
            torch.set_num_threads(update_threads)
            # Values in a few large batches rather than one small one per step: V(s_t) of the
            # rollout, of the observation after it, and of finished episodes' final observations
            # (the bootstrap of a truncation; a termination's is masked out by gae).
            with torch.inference_mode():
                b_v[:] = policy.value(b_s.reshape(T * N, -1), b_g.reshape(T * N, -1)).reshape(T, N)
                b_next_v[:-1] = b_v[1:]
                b_next_v[-1] = policy.value(*obs(state, goal))
                if finals:
                    final_v = policy.value(*obs(stacked([f[2] for f in finals]), stacked([f[3] for f in finals])))
                    steps = np.concatenate([np.full(len(f[1]), f[0]) for f in finals])
                    envs = np.concatenate([f[1] for f in finals])
                    b_next_v[on_learner(steps), on_learner(envs)] = final_v
            adv, ret = gae(b_r, b_v, b_next_v, b_term, b_done, cfg.gamma, cfg.lam)
            if own_loss is not None:   # each step's next observation: the one after it, or its episode's final one
                b_next_s, b_next_g = torch.empty_like(b_s), torch.empty_like(b_g)
                b_next_s[:-1], b_next_g[:-1] = b_s[1:], b_g[1:]
                b_next_s[-1], b_next_g[-1] = obs(state, goal)
                if finals:
                    final_s, final_g = obs(stacked([f[2] for f in finals]), stacked([f[3] for f in finals]))
                    b_next_s[on_learner(steps), on_learner(envs)] = final_s
                    b_next_g[on_learner(steps), on_learner(envs)] = final_g
            if update_state_norm:
                state_norm.update(torch.stack(raw_s))
            goal_norm.update(torch.stack(raw_g))
            collect_s = time.perf_counter() - t0

            # --- PPO update -------------------------------------------------------------
            B = N * T
            f_s, f_g, f_a = b_s.reshape(B, -1), b_g.reshape(B, -1), b_a.reshape(B, -1)
            f_noise = b_noise.reshape(B, Z)
            f_mem = b_mem.reshape(B, M)
            f_logp, f_adv, f_ret = b_logp.reshape(B), adv.reshape(B), ret.reshape(B)
            stats = dict.fromkeys(UPDATE_STATS, 0.0)
            n_mb = 0
            for _ in range(cfg.epochs):
                if cfg.target_kl > 0 and n_mb and stats["approx_kl"] / n_mb > cfg.target_kl:
                    break  # the policy moved far enough from the one that collected the batch
                perm = torch.randperm(B, generator=gen, device=dev)
                for start in range(0, B, cfg.minibatch):
                    idx = perm[start:start + cfg.minibatch]
                    if own_loss is not None:
                        pg_loss, v_loss, entropy = own_loss({
                            "state": f_s[idx], "goal": f_g[idx], "sample": f_a[idx], "memory": f_mem[idx],
                            "reward": b_r.reshape(B)[idx], "terminated": b_term.reshape(B)[idx],
                            "next_state": b_next_s.reshape(B, -1)[idx], "next_goal": b_next_g.reshape(B, -1)[idx]},
                            cfg.gamma)
                        log_ratio = torch.zeros((), device=dev)   # no likelihood ratio: not PPO
                        ratio, penalty = log_ratio.exp(), 0.0
                    else:
                        dist = act(f_s[idx], f_g[idx], f_noise[idx] if Z else None, f_mem[idx])
                        logp = dist.log_prob(f_a[idx])
                        log_ratio = logp - f_logp[idx]
                        ratio = log_ratio.exp()
                        a = f_adv[idx]
                        if cfg.normalize_advantages and len(idx) > 1:
                            a = (a - a.mean()) / (a.std() + 1e-8)
                        pg_loss = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                        entropy = dist.entropy().mean()
                        v_loss = 0.5 * ((policy.value(f_s[idx], f_g[idx]) - f_ret[idx]) ** 2).mean()
                        penalty = dist.penalty
                    loss = pg_loss - cfg.entropy_coef * entropy + v_loss + penalty
                    if not torch.isfinite(loss):
                        raise FloatingPointError(
                            f"training diverged at iteration {iteration + 1} (non-finite loss); {out} keeps the "
                            "last checkpoint: lower the step sizes or the clip, or set target_kl, and --resume")
                    policy_opt.zero_grad(), value_opt.zero_grad()
                    loss.backward()
                    if cfg.max_grad_norm > 0:
                        nn.utils.clip_grad_norm_(policy_params, cfg.max_grad_norm)
                        nn.utils.clip_grad_norm_(value_params, cfg.max_grad_norm)
                    policy_opt.step(), value_opt.step()
                    with torch.no_grad():  # summed on the device in float64 (as Python floats would be): no sync
                        for k, v in (("policy_loss", pg_loss), ("value_loss", v_loss), ("entropy", entropy),
                                     ("approx_kl", ((ratio - 1) - log_ratio).mean()),
                                     ("clip_frac", ((ratio - 1).abs() > cfg.clip).float().mean())):
                            stats[k] = stats[k] + v.double()
                    n_mb += 1
            iteration += 1
            samples += B
            elapsed = time.perf_counter() - t0

            # --- log ----------------------------------------------------------------------
            row = {"iteration": iteration, "samples": samples, "samples_per_s": B / elapsed,
                   "collect_samples_per_s": B / collect_s, "reward": b_r.mean().item(),
                   "episode_length": float(np.mean(finished_lengths)) if finished_lengths else math.nan,
                   "episodes": len(finished_lengths), "falls": int(b_term.sum())}
            row.update({k if k.startswith("r_") else f"r_{k}": v for k, v in terms.items()})  # no r_r_cv
            row.update(diagnostics)
            row.update({k: float(v) / max(n_mb, 1) for k, v in stats.items()})
            row["minibatches"] = n_mb  # fewer than epochs x batch / minibatch when target_kl ended the update
            if M:  # a held-choice model's choices made (the gating's policy steps, the option-critic's switches)
                row["choices"] = int(b_a[..., -1].sum())
            rows.append(row)
            if time.perf_counter() - written["at"] >= LOG_FILES_EVERY_S:
                write_log_files()
            board.add(row)
            bar.update(B)
            bar.set_postfix(reward=f"{row['reward']:.3f}", ep_len=f"{row['episode_length']:.1f}")

            last = snapshot()
            rate = (samples - run_start_samples) / max(time.perf_counter() - run_start, 1e-9)
            wants_stop = bool(on_iteration and on_iteration(
                {**row, "budget": total_iters * cfg.batch_size,
                 "eta_s": (total_iters - iteration) * cfg.batch_size / max(rate, 1e-9)}))
            if samples >= next_ckpt or iteration >= total_iters or wants_stop:
                write_log_files()  # first: a resumed run reads its rows back from metrics.csv
                write_checkpoint(ckpt_path, *last)
                next_ckpt = (samples // cfg.checkpoint_every + 1) * cfg.checkpoint_every
            if wants_stop:
                stopped = True
                break
    except KeyboardInterrupt:
        write_log_files()
        write_checkpoint(ckpt_path, *last)  # the last iteration boundary: resume continues exactly
        raise
    finally:
        torch.set_num_threads(update_threads)
        bar.close()
        board.close()
        write_log_files()  # also after a divergence: every finished iteration's row
    return {"rows": rows, "samples": samples, "iteration": iteration, "stopped": stopped}


def float_vector(v, n: int) -> bool:
    """Whether ``v`` is an (n,) float array: numpy, or a torch tensor (an env with torch_arrays)."""
    if torch.is_tensor(v):
        return tuple(v.shape) == (n,) and v.is_floating_point()
    return isinstance(v, np.ndarray) and v.shape == (n,) and v.dtype.kind == "f"


def reward_terms(info: dict, num_envs: int, diagnostics: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The per-environment reward terms of a step's ``info``: its float arrays of shape (N,) but
    the env's ``diagnostics`` (figures that are not terms of the reward, e.g. a speed)."""
    return {k: v for k, v in info.items()
            if float_vector(v, num_envs) and not k.startswith("final_") and k not in diagnostics}


def diagnostic_values(info: dict, diagnostics: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The env's ``diagnostics`` (names of (N,) float arrays of ``info``) that this step reports."""
    return {k: info[k] for k in diagnostics if k in info}
