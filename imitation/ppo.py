"""PPO pre-training of MCP (or a baseline policy) on the imitation task, CleanRL-style.

``train`` reads top to bottom: build the batch env, the policy, the optimisers and the
normalisers; then per iteration collect ``num_envs x steps_per_env`` samples with the batch env
(no Gymnasium wrapper), compute GAE(lambda) advantages and TD(lambda) returns (``gae``), update
with the clipped PPO objective, log a row of ``metrics.csv`` (rewritten with
``learning_curve.png`` every ``LOG_FILES_EVERY_S`` and before each checkpoint), and checkpoint
every ``checkpoint_every`` samples. Checkpoints are written at iteration
boundaries and hold everything the next iteration depends on (parameters, optimiser state,
normalisers, every RNG and the environments' full state), so ``resume=True`` continues exactly
as an uninterrupted run would. Ctrl-C writes the last iteration boundary's checkpoint.
At the end the MCP primitives are exported into ``out_dir/primitives/`` (``primitive_set``).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import operator
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from motion.formats import content_sha256
from primo.files import atomic_open, atomic_write_bytes

from . import policies, tasks
from .imitation_env import ImitationConfig, ImitationEnv

PRESETS = Path(__file__).resolve().parent / "presets"
# The update's figures, means over its minibatches, in every metrics row.
UPDATE_STATS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
CHECKPOINT = "checkpoint.safetensors"
#: metrics.csv and learning_curve.png are rewritten at most this often (and before every
#: checkpoint, and when the run ends): drawing the curve costs ~0.3 s of CPU (1.2-1.8 s on a
#: busy 2-core machine) and rewriting the CSV grows with the rows (~0.09 s at 5,000), against
#: iterations of about 1.5 s.
LOG_FILES_EVERY_S = 30.0
CHECKPOINT_FORMAT = 1
# Samples per iteration at most: 256 times the paper's 4096; a humanoid transfer sample's rollout
# (observation, action, log-probabilities, values, advantages) is ~3 KB, so ~3 GB per iteration.
MAX_BATCH = 2 ** 20


@dataclass
class PPOConfig:
    """num_envs x steps_per_env samples per iteration (the batch), split into minibatches of
    ``minibatch`` for ``epochs`` passes. optimizer: "sgd" (with ``momentum``, as the paper's
    tables) or "adam"; separate step sizes for the policy and the value function. clip: the
    likelihood-ratio clip epsilon. gamma, lam: discount and TD(lambda) = GAE(lambda).
    max_grad_norm: 0 for none. target_kl: end an iteration's epochs early once the approximate
    KL to the collecting policy passes it (0 for never). budget and checkpoint_every count samples.
    Each numeric field's range is its ``metadata`` (ge/gt/le/lt), checked by ``validate``."""

    policy: str = "mcp"
    policy_options: dict = field(default_factory=lambda: {"k": 8})
    num_envs: int = field(default=64, metadata={"ge": 1, "le": 2 ** 16})
    steps_per_env: int = field(default=64, metadata={"ge": 1, "le": 2 ** 16})
    minibatch: int = field(default=256, metadata={"ge": 1, "le": 2 ** 20})
    epochs: int = field(default=1, metadata={"ge": 1, "le": 100})
    optimizer: str = field(default="sgd", metadata={"choices": ("sgd", "adam")})
    momentum: float = field(default=0.9, metadata={"ge": 0.0, "lt": 1.0})
    policy_lr: float = field(default=2e-5, metadata={"gt": 0.0, "le": 1.0})
    value_lr: float = field(default=1e-2, metadata={"gt": 0.0, "le": 1.0})
    clip: float = field(default=0.02, metadata={"gt": 0.0, "le": 1.0})
    gamma: float = field(default=0.95, metadata={"ge": 0.0, "le": 1.0})
    lam: float = field(default=0.95, metadata={"ge": 0.0, "le": 1.0})
    entropy_coef: float = field(default=0.0, metadata={"ge": 0.0, "le": 1.0})
    max_grad_norm: float = field(default=0.0, metadata={"ge": 0.0, "le": 1e6})
    target_kl: float = field(default=0.0, metadata={"ge": 0.0, "le": 100.0})
    normalize_advantages: bool = True
    obs_clip: float = field(default=10.0, metadata={"gt": 0.0, "le": 1e6})
    seed: int = field(default=0, metadata={"ge": 0, "le": 2 ** 63 - 1})
    checkpoint_every: int = field(default=1_000_000, metadata={"ge": 1, "le": 10 ** 10})
    budget: int = field(default=20_000_000, metadata={"ge": 1, "le": 10 ** 10})

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.steps_per_env

    def validate(self) -> "PPOConfig":
        """Check every field's type and range (its ``metadata``, which the job service's schema
        shows too) and the batch bound; a ValueError starting with the field's name."""
        for f in dataclasses.fields(self):
            value, bounds = getattr(self, f.name), f.metadata
            if f.type == "bool" and not isinstance(value, bool):
                raise ValueError(f"{f.name} must be true or false, got {value!r}")
            if f.type in ("int", "float"):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                        f.type == "int" and not isinstance(value, int)):
                    raise ValueError(f"{f.name} must be a{' whole' if f.type == 'int' else ''} number, got {value!r}")
                if not math.isfinite(value):
                    raise ValueError(f"{f.name} must be a finite number, got {value!r}")
            for op, words in (("ge", "at least"), ("gt", "above"), ("le", "at most"), ("lt", "below")):
                if op in bounds and not getattr(operator, op)(value, bounds[op]):
                    raise ValueError(f"{f.name} must be {words} {bounds[op]}, got {value!r}")
            if "choices" in bounds and value not in bounds["choices"]:
                raise ValueError(f"{f.name} must be one of {', '.join(map(repr, bounds['choices']))}, got {value!r}")
        if self.batch_size > MAX_BATCH:
            raise ValueError(f"num_envs x steps_per_env must be at most {MAX_BATCH} samples per iteration "
                             f"(~3 KB of rollout memory each), got {self.num_envs} x {self.steps_per_env}")
        if self.policy not in policies.POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; known: {', '.join(policies.POLICIES)}")
        return self


def preset_names() -> list[str]:
    """The bundled presets' names (``imitation/presets/NAME.toml``), sorted."""
    return sorted(p.stem for p in PRESETS.glob("*.toml"))


def load_preset(name: str) -> PPOConfig:
    """A bundled preset by name. Never a path: the name is looked up among ``preset_names()``
    before anything is opened, so a request field (the service's ``preset``) cannot reach the
    filesystem. A TOML file of the user's is ``load_preset_file``'s."""
    known = preset_names()
    if not isinstance(name, str) or name not in known:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(known)}")
    return load_preset_file(PRESETS / f"{name}.toml")


def load_preset_file(path: str | Path) -> PPOConfig:
    """A preset from a TOML file (the CLI's ``--preset FILE.toml``). Keys are PPOConfig's
    fields; an unknown key is an error naming it and the file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such preset file")
    with open(path, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: {e}") from None
    fields = {f.name: f for f in dataclasses.fields(PPOConfig)}
    for key, value in data.items():
        if key not in fields:
            raise ValueError(f"{path}: unknown key {key!r}; known: {', '.join(fields)}")
        if key == "policy_options" and not isinstance(value, dict):
            raise ValueError(f"{path}: policy_options must be a table")
    try:
        return PPOConfig(**data).validate()
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}") from None


def preset_from_argument(value: str) -> PPOConfig:
    """The CLI's ``--preset``: a bundled preset's name, or a path to a ``.toml`` file."""
    if value in preset_names():
        return load_preset(value)
    if value.endswith(".toml"):
        return load_preset_file(value)
    raise ValueError(f"unknown preset {value!r}; known: {', '.join(preset_names())}, or a .toml file")


# --- GAE(lambda) ---------------------------------------------------------------------------

def gae(rewards, values, next_values, terminated, done, gamma: float, lam: float):
    """Advantages and TD(lambda) returns (T, N) of a rollout.

    values[t] = V(s_t); next_values[t] = V(s_{t+1}) of the observation that followed step t --
    for a finished episode its final observation, not the next episode's first. terminated: no
    bootstrap (the value after a fall is 0); done = terminated | truncated: the recursion stops
    at an episode's end, and a truncated step still bootstraps with its final observation's value.
    """
    T = rewards.shape[0]
    not_term = 1.0 - terminated.to(rewards.dtype)
    not_done = 1.0 - done.to(rewards.dtype)
    delta = rewards + gamma * next_values * not_term - values
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(T)):
        last = delta[t] + gamma * lam * not_done[t] * last
        adv[t] = last
    return adv, adv + values


# --- observation normalisation ---------------------------------------------------------------

class RunningNorm(nn.Module):
    """Running mean and variance of observations (float64, Chan's parallel update), applied as
    (x - mean) / sqrt(var + eps), clipped to +-clip. Buffers, so they save with the model."""

    def __init__(self, size: int, clip: float = 10.0, eps: float = 1e-8):
        super().__init__()
        self.clip, self.eps = float(clip), float(eps)
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        bmean, bvar = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = bmean - self.mean
        m2 = self.var * self.count + bvar * n + delta ** 2 * self.count * n / total
        self.mean.copy_(self.mean + delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    @classmethod
    def from_tensors(cls, tensors: dict, prefix: str, clip: float = 10.0) -> "RunningNorm":
        """The normaliser saved in ``tensors`` under ``prefix`` (e.g. "state_norm.")."""
        own = prefixed(tensors, prefix)
        norm = cls(own["mean"].shape[0], clip)
        norm.load_state_dict(own)
        return norm

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = (x.to(torch.float64) - self.mean) / torch.sqrt(self.var + self.eps)
        return y.clamp(-self.clip, self.clip).to(torch.float32)


# --- checkpoints -----------------------------------------------------------------------------

def prefixed(tensors: dict, prefix: str) -> dict:
    """The tensors named ``prefix...``, with the prefix taken off their names."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def env_state(env: ImitationEnv, state: np.ndarray, goal: np.ndarray) -> tuple[dict, dict]:
    """The environments' snapshot and current observations as checkpoint tensors and JSON."""
    arrays, meta = env.snapshot()
    arrays.update({"state": state, "goal": goal})
    return {f"env.{k}": torch.from_numpy(np.array(v)) for k, v in arrays.items()}, meta


def restore_env(env: ImitationEnv, tensors: dict, meta: dict) -> tuple[np.ndarray, np.ndarray]:
    """Restore a checkpoint's environments; returns their observations (state, goal)."""
    arrays = {k: v.numpy() for k, v in prefixed(tensors, "env.").items()}
    env.restore(arrays, meta)
    return arrays["state"].copy(), arrays["goal"].copy()


def optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict, dict]:
    """An optimiser's state: per-parameter tensors (momentum buffers, Adam moments and steps) as
    tensors, the rest (param groups, scalar entries) as JSON."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for key, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}.{pid}.{key}"] = v.detach().clone().contiguous()
            else:
                scalars[f"{pid}.{key}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def load_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict, meta: dict) -> None:
    state: dict = {}
    for name, v in tensors.items():
        if name.startswith(prefix + "."):
            pid, key = name[len(prefix) + 1:].split(".", 1)
            state.setdefault(int(pid), {})[key] = v.clone()
    for name, v in meta["scalars"].items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def read_checkpoint(path: Path) -> tuple[dict, dict]:
    from safetensors.torch import load_file
    from safetensors import safe_open
    tensors = load_file(str(path))
    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()["primo"])
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a primo checkpoint of format {CHECKPOINT_FORMAT}")
    return tensors, meta


def write_checkpoint(path: Path, tensors: dict, meta: dict) -> None:
    from safetensors.torch import save
    atomic_write_bytes(path, save(tensors, metadata={"primo": json.dumps(meta)}))


# --- logging ---------------------------------------------------------------------------------

def write_metrics(path: Path, rows: list[dict]) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with atomic_open(path, "w") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)


def read_metrics(path: Path) -> list[dict]:
    if not path.exists():
        return []
    def number(v):
        if v in ("", None):
            return math.nan
        try:
            return int(v)
        except ValueError:
            return float(v)
    with open(path, newline="") as f:
        return [{k: number(v) for k, v in row.items()} for row in csv.DictReader(f)]


def plot_learning_curve(path: Path, rows: list[dict]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    samples = [r["samples"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(samples, [r["reward"] for r in rows], label="reward / step")
    # Rows of a run resumed by another version of primo may lack terms, or have others.
    terms = list(dict.fromkeys(k for r in rows for k in r if k.startswith("r_")))
    for key in terms:
        a.plot(samples, [r.get(key, math.nan) for r in rows], label=key[2:], alpha=0.6)
    a.set_xlabel("samples"), a.set_ylabel("mean reward per step"), a.legend(fontsize=8)
    b.plot(samples, [r["episode_length"] for r in rows])
    b.set_xlabel("samples"), b.set_ylabel("mean episode length (steps)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def file_hashes(clips: list) -> list[dict]:
    """Each clip file's content hash (``motion.formats.content_sha256``: its numbers rounded, so
    that the same corpus regenerated on another CPU keeps its hashes)."""
    return [{"file": str(c), "content_sha256": content_sha256(c)} for c in clips]


# --- the trainer -----------------------------------------------------------------------------

def make_pretrain_env(character: str, clips: list, num_envs: int, seed: int,
                      env_config: ImitationConfig | None = None):
    """The pre-training task's batch env: imitation of ``clips`` (humanoid, biped, T-Rex), or
    for the Ant, which has no motion data, the direction task (``clips`` must be empty)."""
    if character == "ant":
        if clips:
            raise ValueError("the Ant pre-trains on the direction task: it takes no clips")
        return tasks.make("direction", "ant", num_envs, seed)
    if not clips:
        raise ValueError(f"pre-training the {character} needs reference clips (--clips)")
    return ImitationEnv(character, list(clips), num_envs=num_envs, seed=seed, config=env_config)


def train(character: str, clips: list, config: PPOConfig, out_dir: str | Path, resume: bool = False,
          progress: bool = True, env_config: ImitationConfig | None = None,
          on_iteration: Callable[[dict], bool | None] | None = None) -> dict:
    """Pre-train ``config.policy`` on ``character`` for ``config.budget`` samples: imitation of
    ``clips``, or the direction task for the Ant. Writes into ``out_dir`` (metrics.csv,
    learning_curve.png, tensorboard/, checkpoint.safetensors) and, for MCP, the primitive set
    ``out_dir/primitives/`` with the pre-training gating network beside it. Returns the final
    metrics row plus paths."""
    from .primitive_set import export_primitives

    cfg = config.validate()
    out = Path(out_dir)
    env = make_pretrain_env(character, clips, cfg.num_envs, cfg.seed, env_config)
    torch.manual_seed(cfg.seed)
    policy = policies.build(cfg.policy, env.state_size, env.goal_size, env.action_size, **cfg.policy_options)
    state_norm = RunningNorm(env.state_size, cfg.obs_clip)
    goal_norm = RunningNorm(env.goal_size, cfg.obs_clip)
    task = "direction" if character == "ant" else "imitation"
    run = run_ppo(env, policy, cfg, out, state_norm=state_norm, goal_norm=goal_norm,
                  meta={"character": character, "task": task, "clips": [str(c) for c in clips]},
                  resume=resume, progress=progress, on_iteration=on_iteration)
    final = run["rows"][-1] if run["rows"] else {}
    info = {"character": character, "task": task, "policy": cfg.policy,
            "k": cfg.policy_options.get("k") if cfg.policy == "mcp" else None,
            "state_size": env.state_size, "goal_size": env.goal_size, "action_size": env.action_size,
            "clips": file_hashes([c for c in clips if isinstance(c, (str, Path))]),
            "budget": cfg.budget, "samples": run["samples"], "final_metrics": final}
    exported = None
    if cfg.policy == "mcp" and not run["stopped"]:
        exported = export_primitives(policy, state_norm, info, out / "primitives", goal_norm=goal_norm)
    return {**final, "samples": run["samples"], "iteration": run["iteration"], "stopped": run["stopped"],
            "checkpoint": str(out / CHECKPOINT), "metrics": str(out / "metrics.csv"),
            "learning_curve": str(out / "learning_curve.png"), "primitives": str(exported) if exported else None}


def run_ppo(env, policy: nn.Module, cfg: PPOConfig, out: Path, *, state_norm: RunningNorm, goal_norm: RunningNorm,
            meta: dict, resume: bool = False, progress: bool = True, update_state_norm: bool = True,
            on_iteration: Callable[[dict], bool | None] | None = None) -> dict:
    """The PPO loop over a batch env (any task of ``tasks``) until ``cfg.budget`` samples.

    Only parameters with ``requires_grad`` are optimised (frozen primitives stay bit-identical);
    ``update_state_norm=False`` keeps the state normaliser as given (frozen primitives expect
    theirs). ``meta`` (character, task, ...) goes into the checkpoint, and a resumed run must
    match it. ``on_iteration(row)`` is called after every iteration with its metrics row plus
    ``budget`` and ``eta_s``; returning True stops the run at that iteration boundary, with a
    checkpoint. Returns rows, samples, iteration and stopped."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    ckpt_path, metrics_path, curve_path = out / CHECKPOINT, out / "metrics.csv", out / "learning_curve.png"
    if not resume and ckpt_path.exists():
        raise ValueError(f"{out} already holds a checkpoint: pass --resume to continue it, or choose another --out")
    if resume and not ckpt_path.exists():
        raise ValueError(f"{ckpt_path}: no checkpoint to resume")

    N, T = cfg.num_envs, cfg.steps_per_env
    update_threads = torch.get_num_threads()
    value_params = [p for n, p in policy.named_parameters() if n.startswith("value_net") and p.requires_grad]
    policy_params = [p for n, p in policy.named_parameters() if not n.startswith("value_net") and p.requires_grad]

    def make_opt(params, lr):
        if cfg.optimizer == "sgd":
            return torch.optim.SGD(params, lr=lr, momentum=cfg.momentum)
        return torch.optim.Adam(params, lr=lr, eps=1e-5)

    policy_opt, value_opt = make_opt(policy_params, cfg.policy_lr), make_opt(value_params, cfg.value_lr)
    gen = torch.Generator().manual_seed(cfg.seed)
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
        gen.set_state(tensors["torch_generator"])
        episode_len[:] = tensors["episode_len"].numpy()
        state, goal = restore_env(env, tensors, saved["env"])
        iteration, samples = saved["iteration"], saved["samples"]
        rows = [r for r in read_metrics(metrics_path) if r["samples"] <= samples]
    else:
        state, goal = env.reset(seed=cfg.seed)

    def snapshot() -> tuple[dict, dict]:
        """Everything the next iteration depends on, copied now (an iteration boundary)."""
        tensors = {f"policy.{k}": v.detach().clone().contiguous() for k, v in policy.state_dict().items()}
        tensors.update({f"state_norm.{k}": v.clone() for k, v in state_norm.state_dict().items()})
        tensors.update({f"goal_norm.{k}": v.clone() for k, v in goal_norm.state_dict().items()})
        pt, pm = optimizer_tensors("policy_opt", policy_opt)
        vt, vm = optimizer_tensors("value_opt", value_opt)
        et, em = env_state(env, state, goal)
        tensors.update(pt), tensors.update(vt), tensors.update(et)
        tensors["torch_generator"] = gen.get_state()
        tensors["episode_len"] = torch.from_numpy(episode_len.copy())
        saved = {**meta, "format": CHECKPOINT_FORMAT, "iteration": iteration, "samples": samples,
                 "config": dataclasses.asdict(cfg), "policy_opt": pm, "value_opt": vm, "env": em}
        return tensors, saved

    def obs(s, g) -> tuple[torch.Tensor, torch.Tensor]:
        return state_norm(torch.from_numpy(s)), goal_norm(torch.from_numpy(g))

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
    board = TensorBoard(out / "tensorboard", rows)
    last = snapshot()
    next_ckpt = (samples // cfg.checkpoint_every + 1) * cfg.checkpoint_every
    stopped = False
    run_start, run_start_samples = time.perf_counter(), samples
    try:
        while iteration < total_iters:
            t0 = time.perf_counter()
            # --- collect T steps of N environments with the current policy ----------------
            b_s = torch.zeros(T, N, env.state_size)
            b_g = torch.zeros(T, N, env.goal_size)
            b_a = torch.zeros(T, N, env.action_size)
            b_logp, b_v, b_next_v, b_r = (torch.zeros(T, N) for _ in range(4))
            b_term, b_done = torch.zeros(T, N, dtype=torch.bool), torch.zeros(T, N, dtype=torch.bool)
            raw_s, raw_g = [], []
            # Inference on one thread while MuJoCo's pool steps the physics: torch's idle
            # threads spin-wait after each small product and take the cores from the physics.
            torch.set_num_threads(1)
            terms: dict[str, float] = {}
            diagnostics: dict[str, float] = {}
            finished_lengths: list[int] = []
            finals: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
            for t in range(T):
                raw_s.append(state), raw_g.append(goal)
                s, g = obs(state, goal)
                with torch.inference_mode():
                    dist = policy(s, g)
                    action = dist.sample(gen)
                    b_logp[t] = dist.log_prob(action)
                b_s[t], b_g[t], b_a[t] = s, g, action
                state, goal, reward, terminated, truncated, info = env.step(action.numpy())
                b_r[t] = torch.from_numpy(reward)
                b_term[t], b_done[t] = torch.from_numpy(terminated), torch.from_numpy(terminated | truncated)
                for k, v in reward_terms(info, N, diagnostic_names).items():
                    terms[k] = terms.get(k, 0.0) + float(np.mean(v)) / T
                for k, v in diagnostic_values(info, diagnostic_names).items():
                    diagnostics[k] = diagnostics.get(k, 0.0) + float(np.mean(v)) / T
                episode_len += 1
                if "done" in info and len(info["done"]):
                    done = info["done"]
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
                    final_v = policy.value(*obs(np.concatenate([f[2] for f in finals]),
                                                np.concatenate([f[3] for f in finals])))
                    steps = np.concatenate([np.full(len(f[1]), f[0]) for f in finals])
                    envs = np.concatenate([f[1] for f in finals])
                    b_next_v[torch.from_numpy(steps), torch.from_numpy(envs)] = final_v
            adv, ret = gae(b_r, b_v, b_next_v, b_term, b_done, cfg.gamma, cfg.lam)
            if update_state_norm:
                state_norm.update(torch.from_numpy(np.stack(raw_s)))
            goal_norm.update(torch.from_numpy(np.stack(raw_g)))
            collect_s = time.perf_counter() - t0

            # --- PPO update -------------------------------------------------------------
            B = N * T
            f_s, f_g, f_a = b_s.reshape(B, -1), b_g.reshape(B, -1), b_a.reshape(B, -1)
            f_logp, f_adv, f_ret = b_logp.reshape(B), adv.reshape(B), ret.reshape(B)
            stats = dict.fromkeys(UPDATE_STATS, 0.0)
            n_mb = 0
            for _ in range(cfg.epochs):
                if cfg.target_kl > 0 and n_mb and stats["approx_kl"] / n_mb > cfg.target_kl:
                    break  # the policy moved far enough from the one that collected the batch
                perm = torch.randperm(B, generator=gen)
                for start in range(0, B, cfg.minibatch):
                    idx = perm[start:start + cfg.minibatch]
                    dist = policy(f_s[idx], f_g[idx])
                    logp = dist.log_prob(f_a[idx])
                    log_ratio = logp - f_logp[idx]
                    ratio = log_ratio.exp()
                    a = f_adv[idx]
                    if cfg.normalize_advantages and len(idx) > 1:
                        a = (a - a.mean()) / (a.std() + 1e-8)
                    pg_loss = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                    entropy = dist.entropy().mean()
                    v_loss = 0.5 * ((policy.value(f_s[idx], f_g[idx]) - f_ret[idx]) ** 2).mean()
                    loss = pg_loss - cfg.entropy_coef * entropy + v_loss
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
                    with torch.no_grad():
                        stats["policy_loss"] += pg_loss.item()
                        stats["value_loss"] += v_loss.item()
                        stats["entropy"] += entropy.item()
                        stats["approx_kl"] += ((ratio - 1) - log_ratio).mean().item()
                        stats["clip_frac"] += ((ratio - 1).abs() > cfg.clip).float().mean().item()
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
            row.update({k: v / max(n_mb, 1) for k, v in stats.items()})
            row["minibatches"] = n_mb  # fewer than epochs x batch / minibatch when target_kl ended the update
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


def reward_terms(info: dict, num_envs: int, diagnostics: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The per-environment reward terms of a step's ``info``: its float arrays of shape (N,) but
    the env's ``diagnostics`` (figures that are not terms of the reward, e.g. a speed)."""
    return {k: v for k, v in info.items()
            if isinstance(v, np.ndarray) and v.shape == (num_envs,) and v.dtype.kind == "f"
            and not k.startswith("final_") and k not in diagnostics}


def diagnostic_values(info: dict, diagnostics: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The env's ``diagnostics`` (names of (N,) float arrays of ``info``) that this step reports."""
    return {k: info[k] for k in diagnostics if k in info}


class TensorBoard:
    """Each metrics row as TensorBoard scalars (``out/tensorboard/``), keyed by samples. A resumed
    run appends to the same folder; rows already logged before the checkpoint are not repeated."""

    def __init__(self, folder: Path, rows: list[dict]):
        from tensorboardX import SummaryWriter
        self.writer = SummaryWriter(str(folder), purge_step=int(rows[-1]["samples"]) + 1 if rows else None)

    def add(self, row: dict) -> None:
        for key, value in row.items():
            if key not in ("iteration", "samples") and isinstance(value, (int, float)) and math.isfinite(value):
                group = "reward" if key == "reward" or key.startswith("r_") else (
                    "episode" if key in ("episode_length", "episodes", "falls") else
                    "speed" if key.endswith("per_s") else
                    "loss" if key in UPDATE_STATS or key == "minibatches" else "task")  # a task's diagnostics
                self.writer.add_scalar(f"{group}/{key}", value, int(row["samples"]))
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
