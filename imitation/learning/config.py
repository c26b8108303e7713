"""PPO's settings (``PPOConfig``) and the TOML presets (``imitation/presets/NAME.toml``).

Imports neither torch nor MuJoCo: the job service's API process validates requests with it.
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

PRESETS = Path(__file__).resolve().parent.parent / "presets"
#: Policy name -> "module:Class" of its network (``policies.build`` builds them): strings, so
#: that checking a config imports no torch. A new policy is its class plus one line here.
POLICIES: dict[str, str] = {
    "mcp": "imitation.learning.policies:MCPPolicy",
    "scratch": "imitation.learning.policies:ScratchPolicy",
}


@dataclass
class PPOConfig:
    """num_envs x steps_per_env samples per iteration (the batch), split into minibatches of
    ``minibatch`` for ``epochs`` passes. optimizer: "sgd" (with ``momentum``, as the paper's
    tables) or "adam"; separate step sizes for the policy and the value function. clip: the
    likelihood-ratio clip epsilon. gamma, lam: discount and TD(lambda) = GAE(lambda).
    max_grad_norm: 0 for none. target_kl: end an iteration's epochs early once the approximate
    KL to the collecting policy passes it (0 for never). budget and checkpoint_every count samples."""

    policy: str = "mcp"
    policy_options: dict = field(default_factory=lambda: {"k": 8})
    num_envs: int = 64
    steps_per_env: int = 64
    minibatch: int = 256
    epochs: int = 1
    optimizer: str = "sgd"
    momentum: float = 0.9
    policy_lr: float = 2e-5
    value_lr: float = 1e-2
    clip: float = 0.02
    gamma: float = 0.95
    lam: float = 0.95
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.0
    target_kl: float = 0.0
    normalize_advantages: bool = True
    obs_clip: float = 10.0
    seed: int = 0
    checkpoint_every: int = 1_000_000
    budget: int = 20_000_000

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.steps_per_env

    def validate(self) -> "PPOConfig":
        for name in ("num_envs", "steps_per_env", "minibatch", "epochs", "budget", "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if self.policy not in POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; known: {', '.join(POLICIES)}")
        if not 0 < self.clip:
            raise ValueError(f"clip must be positive, got {self.clip}")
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
