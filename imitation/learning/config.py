"""PPO's settings (``PPOConfig``) and the TOML presets (``imitation/presets/NAME.toml``).

Imports neither torch nor MuJoCo: the job service's API process validates requests with it.
"""
from __future__ import annotations

import dataclasses
import math
import operator
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

PRESETS = Path(__file__).resolve().parent.parent / "presets"
# Samples per iteration at most: 256 times the paper's 4096; a humanoid transfer sample's rollout
# (observation, action, log-probabilities, values, advantages) is ~3 KB, so ~3 GB per iteration.
MAX_BATCH = 2 ** 20
#: Policy name -> "module:Class" of its network (``policies.build`` builds them): strings, so
#: that checking a config imports no torch. A new policy is its class plus one line here.
POLICIES: dict[str, str] = {
    "mcp": "imitation.learning.policies:MCPPolicy",
    "scratch": "imitation.learning.policies:ScratchPolicy",
    "finetune": "imitation.learning.policies:FinetunePolicy",
    "moe": "imitation.learning.policies:MOEPolicy",
    "latent": "imitation.learning.policies:LatentPolicy",
    "hierarchical": "imitation.learning.policies:HierarchicalPolicy",
    "option_critic": "imitation.learning.policies:OptionCriticPolicy",
}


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
        if self.policy not in POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; known: {', '.join(POLICIES)}")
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
