"""Policies for the imitation and transfer tasks, chosen by name (``build``).

A policy maps (state (B, S), goal (B, G)) to a diagonal Gaussian over actions (B, A) and has a
value function V(s, g). ``mcp`` is the paper's multiplicative compositional policy (Figure 3):
k Gaussian primitives that see only the state, composed by a gating network w(s, g) in
[0, 1]^k; ``scratch`` the paper's baseline, one Gaussian MLP with a fixed diagonal sigma.
Further baselines (finetune with input injection, hierarchical, option-critic, mixture of
experts, latent space) register the same way (a class here, a line in ``config.POLICIES``) and
the trainer needs no change.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from imitation.envs.tasks import load

from .config import POLICIES


#: Bounds of a primitive's log standard deviation (actions live in about [-1, 1]).
LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0


@dataclass
class ActionDistribution:
    """A diagonal Gaussian: mean and std (B, A)."""

    mean: torch.Tensor
    std: torch.Tensor

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        """(B,) log density of ``action`` (B, A), summed over action dimensions."""
        var = self.std ** 2
        return (-0.5 * ((action - self.mean) ** 2 / var + torch.log(2 * torch.pi * var))).sum(-1)

    def entropy(self) -> torch.Tensor:
        return (0.5 * torch.log(2 * torch.pi * torch.e * self.std ** 2)).sum(-1)

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        noise = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype)
        return self.mean + self.std * noise


def compose(weights: torch.Tensor, means: torch.Tensor, variances: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The multiplicative composition of k Gaussians (the paper's Eq. 11), per action dimension.

    weights (B, k) in [0, 1], not normalised; means, variances (B, k, A). With sigma_i the
    variance: sigma = (sum_i w_i / sigma_i)^-1 and mu = sigma * sum_i (w_i / sigma_i) mu_i.
    (The supplement's Eq. 6 prints mu's normaliser as 1 / sum_i w_i: a typo.) Returns the
    composite mean and variance (B, A).
    """
    precision = weights.unsqueeze(-1) / variances        # (B, k, A): w_i / sigma_i
    variance = 1.0 / precision.sum(dim=1)
    mean = variance * (precision * means).sum(dim=1)
    return mean, variance


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers of ``sizes`` with ReLU between and after them."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class MCPPolicy(nn.Module):
    """The paper's MCP. Primitives: a shared state encoder (512, 256), then per primitive its own
    256 layer and linear heads for mu_i(s) and log sigma_i(s) (state-dependent; here the log
    standard deviation, squared into the variance the composition uses). Gating: a state
    encoder (512, 256) and a goal encoder (512, 256), concatenated, then 256, then k sigmoids.
    Value: V(s, g) with (1024, 512) and a linear output. ReLU throughout."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, k: int = 8,
                 log_std_init: float = -1.0):
        super().__init__()
        self.k, self.action_size = k, action_size
        self.primitive_encoder = mlp([state_size, 512, 256])
        # k primitive layers and heads, batched as one (k, in, out) weight each.
        self.primitive_hidden = nn.Parameter(torch.empty(k, 256, 256))
        self.primitive_hidden_bias = nn.Parameter(torch.zeros(k, 256))
        self.primitive_heads = nn.Parameter(torch.empty(k, 256, 2 * action_size))
        self.primitive_heads_bias = nn.Parameter(torch.zeros(k, 2 * action_size))
        for w in (self.primitive_hidden, self.primitive_heads):
            for i in range(k):
                nn.init.kaiming_uniform_(w.data[i].T, a=5 ** 0.5)
        self.primitive_heads.data.mul_(0.01)  # start near zero mean
        self.primitive_heads_bias.data[:, action_size:] = log_std_init
        self.gate_state = mlp([state_size, 512, 256])
        self.gate_goal = mlp([goal_size, 512, 256])
        self.gate_out = nn.Sequential(nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, k))
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def primitives(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Means and variances (B, k, A) of the k primitives: functions of the state only."""
        h = self.primitive_encoder(state)
        h = torch.relu(torch.einsum("bi,kio->bko", h, self.primitive_hidden) + self.primitive_hidden_bias)
        out = torch.einsum("bki,kio->bko", h, self.primitive_heads) + self.primitive_heads_bias
        mean, log_std = out[..., :self.action_size], out[..., self.action_size:]
        # Bounded, so that no primitive collapses to a point mass (and log-likelihoods to inf).
        return mean, torch.exp(2.0 * log_std.clamp(LOG_STD_MIN, LOG_STD_MAX))

    def gate(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Weights w(s, g) (B, k) in [0, 1]."""
        return torch.sigmoid(self.gate_out(torch.cat([self.gate_state(state), self.gate_goal(goal)], dim=-1)))

    def forward(self, state: torch.Tensor, goal: torch.Tensor) -> ActionDistribution:
        mean, variance = compose(self.gate(state, goal), *self.primitives(state))
        return ActionDistribution(mean, variance.sqrt())

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


class ScratchPolicy(nn.Module):
    """The paper's Scratch baseline: a (1024, 512) ReLU MLP on (state, goal) for the mean, a
    fixed diagonal standard deviation, and the same value function as MCP."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, std: float = 0.2):
        super().__init__()
        self.mean_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, action_size))
        self.register_buffer("std", torch.full((action_size,), float(std)))
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def forward(self, state: torch.Tensor, goal: torch.Tensor) -> ActionDistribution:
        mean = self.mean_net(torch.cat([state, goal], dim=-1))
        return ActionDistribution(mean, self.std.expand_as(mean))

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


def build(name: str, state_size: int, goal_size: int, action_size: int, **options) -> nn.Module:
    """The policy called ``name`` (a key of ``config.POLICIES``: "mcp", "scratch"), with its
    options (e.g. k for MCP)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}")
    return load(POLICIES[name])(state_size, goal_size, action_size, **options)
