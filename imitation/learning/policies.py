"""Policies for the imitation and transfer tasks, chosen by name (``build``): the paper's models
(its supplement, section E).

A policy maps (state (B, S), goal (B, G)) to an action distribution over (B, A) and has a value
function V(s, g) (parameters ``value_net*``, a (1024, 512) ReLU MLP on (s, g) in every model).

- ``mcp``: multiplicative compositional policy (Figure 3): k Gaussian primitives that see only
  the state, composed by a gating network w(s, g) in [0, 1]^k (Eq. 11).
- ``scratch``: one Gaussian MLP (1024, 512) on (s, g), fixed diagonal sigma (E.2).
- ``finetune``: the Scratch network pre-trained by imitation; for a transfer task with other goal
  inputs it is rebuilt with ``pretrain_goal_size`` and the new goal enters by input injection (E.3).
- ``moe``: mixture of experts (Eq. 1): k Gaussian primitives on a shared trunk that sees only the
  state, a softmax gating network w(s, g); the action density is the Gaussian mixture (E.6).
- ``latent``: an encoder q(w | g) (pre-training) or q'(w | s, g) (transfer) to an 8-D Gaussian
  latent, KL-regularised to N(0, I), and a policy pi(a | s, w), reparameterised (E.7).
- ``hierarchical``: k state-only Scratch-sized primitives, each pre-trained on one clip, and a
  softmax gating w(s, g) whose choice of one primitive is held for a walk cycle (E.4).
- ``option_critic``: k options (intra-option Gaussians and terminations on the state), an
  epsilon-greedy policy over options on Q_Omega(s, g, w), trained by Bacon et al.'s updates (E.5).

The PPO loop's contract, the same for every model: ``policy(state, goal, noise=None)`` returns a
distribution with ``mean`` (the deterministic action), ``log_prob``, ``entropy``, ``sample`` and
``penalty`` (a scalar added to the loss: the latent model's beta KL, 0 elsewhere). A model with a
``noise_size`` > 0 is handed standard-normal noise (B, noise_size) that the loop draws from its
seeded generator and keeps with the sample, so the update re-evaluates the same reparameterised
draw; ``noise=None`` means the noise's mean (zero), the deterministic policy. A model with a
``memory_size`` > 0 holds a discrete choice across steps (``held_choice``: the hierarchical
model's primitive, the option-critic's option): it is called ``policy(state, goal, noise,
memory)``, its samples have ``sample_extra`` columns after the action, and the loop carries the
memory with ``initial_memory``/``next_memory``.

What transfer reuses is named ``primitive_*`` in every model that pre-trains (MCP's and MOE's
primitives, the latent model's pi, the finetune network) and what transfer trains fresh is
``gate_*`` (MCP's and MOE's gating, the latent encoder, the injected input weights): the primitive
set (``primitive_set``) and the transfer artifact (``transfer``) are those two groups.
A new model is a class here plus one line in ``config.POLICIES`` (and its shapes and transfer
options in ``primitive_set.MODELS``).
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass

import torch
from torch import nn

from imitation.envs.tasks import load

from .config import POLICIES
from .held_choice import HeldChoiceDistribution, HeldChoiceModel


#: Bounds of a primitive's log standard deviation (actions live in about [-1, 1]).
LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0


@dataclass
class ActionDistribution:
    """A diagonal Gaussian: mean and std (B, A); ``penalty`` a scalar the PPO loss adds."""

    mean: torch.Tensor
    std: torch.Tensor
    penalty: torch.Tensor | float = 0.0

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        """(B,) log density of ``action`` (B, A), summed over action dimensions."""
        var = self.std ** 2
        return (-0.5 * ((action - self.mean) ** 2 / var + torch.log(2 * torch.pi * var))).sum(-1)

    def entropy(self) -> torch.Tensor:
        return (0.5 * torch.log(2 * torch.pi * torch.e * self.std ** 2)).sum(-1)

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        noise = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype, device=self.mean.device)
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

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None) -> ActionDistribution:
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

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None) -> ActionDistribution:
        mean = self.mean_net(torch.cat([state, goal], dim=-1))
        return ActionDistribution(mean, self.std.expand_as(mean))

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


class MixtureDistribution:
    """A mixture of k diagonal Gaussians (the MOE model's action density, Eq. 1): log weights
    (B, k), normalised; means and stds (B, k, A)."""

    penalty = 0.0

    def __init__(self, log_weights: torch.Tensor, means: torch.Tensor, stds: torch.Tensor):
        self.log_weights, self.means, self.stds = log_weights, means, stds

    @property
    def mean(self) -> torch.Tensor:
        """The deterministic action (B, A): the mean of the most probable primitive (MOE activates
        one primitive at a time; the mixture's mean would average incompatible actions)."""
        best = self.log_weights.argmax(dim=-1)
        return self.means[torch.arange(len(best), device=best.device), best]

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        """(B,) log sum_i w_i N(action; mu_i, sigma_i)."""
        var = self.stds ** 2
        per = (-0.5 * ((action.unsqueeze(1) - self.means) ** 2 / var + torch.log(2 * torch.pi * var))).sum(-1)
        return torch.logsumexp(self.log_weights + per, dim=-1)

    def entropy(self) -> torch.Tensor:
        """(B,) an upper bound of the mixture's entropy (it has no closed form): the gating's
        entropy plus the weighted primitives' entropies."""
        w = self.log_weights.exp()
        gaussian = (0.5 * torch.log(2 * torch.pi * torch.e * self.stds ** 2)).sum(-1)
        return (w * (gaussian - self.log_weights)).sum(-1)

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """A primitive per row drawn by its weight, then an action from its Gaussian."""
        which = torch.multinomial(self.log_weights.exp(), 1, generator=generator).squeeze(-1)
        rows = torch.arange(len(which), device=which.device)
        noise = torch.randn(self.means[:, 0].shape, generator=generator, dtype=self.means.dtype,
                            device=self.means.device)
        return self.means[rows, which] + self.stds[rows, which] * noise


class MOEPolicy(nn.Module):
    """The paper's mixture of experts (E.6, Eq. 1). Primitives: one (1024, 512) ReLU trunk on the
    state, then per primitive a linear head for mu_i(s) and log sigma_i(s). Gating: a (1024, 512)
    ReLU MLP on (s, g), then a softmax over the k primitives. Transfer trains a new gating
    (``gate_*``) over the frozen primitives (``primitive_*``)."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, k: int = 8,
                 log_std_init: float = -1.0):
        super().__init__()
        self.k, self.action_size = k, action_size
        self.primitive_trunk = mlp([state_size, 1024, 512])
        self.primitive_heads = nn.Parameter(torch.empty(k, 512, 2 * action_size))
        self.primitive_heads_bias = nn.Parameter(torch.zeros(k, 2 * action_size))
        for i in range(k):
            nn.init.kaiming_uniform_(self.primitive_heads.data[i].T, a=5 ** 0.5)
        self.primitive_heads.data.mul_(0.01)  # start near zero mean
        self.primitive_heads_bias.data[:, action_size:] = log_std_init
        self.gate_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, k))
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def primitives(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Means and standard deviations (B, k, A) of the k primitives: functions of the state only."""
        out = torch.einsum("bi,kio->bko", self.primitive_trunk(state), self.primitive_heads) + self.primitive_heads_bias
        mean, log_std = out[..., :self.action_size], out[..., self.action_size:]
        return mean, torch.exp(log_std.clamp(LOG_STD_MIN, LOG_STD_MAX))

    def gate(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Log weights (B, k) of the softmax gating w(s, g) (the weights sum to 1)."""
        return torch.log_softmax(self.gate_net(torch.cat([state, goal], dim=-1)), dim=-1)

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None) -> MixtureDistribution:
        return MixtureDistribution(self.gate(state, goal), *self.primitives(state))

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


class FinetunePolicy(nn.Module):
    """The paper's Finetune model (E.3): the Scratch network (a (1024, 512) ReLU MLP on (s, g),
    fixed diagonal std), pre-trained by imitation, then trained whole on the transfer task.

    Built with ``pretrain_goal_size`` (the goal size it was pre-trained with) for a task of another
    goal, the network keeps its pre-trained inputs (s, g_pre), with g_pre held at zero (the
    pre-training goal normaliser's mean), and the task's goal enters by input injection (Berseth
    et al. 2018): a bias-free linear map ``gate_inject`` of the new goal added to the first layer's
    pre-activation. Its weights start at zero, so until training moves them the actions are
    exactly the pre-trained network's (its own sum, plus an exact zero)."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, std: float = 0.2,
                 pretrain_goal_size: int | None = None):
        super().__init__()
        self.pretrain_goal_size = pretrain_goal_size
        inputs = state_size + (goal_size if pretrain_goal_size is None else pretrain_goal_size)
        self.primitive_net = nn.Sequential(mlp([inputs, 1024, 512]), nn.Linear(512, action_size))
        self.register_buffer("std", torch.full((action_size,), float(std)))
        if pretrain_goal_size is not None:
            self.gate_inject = nn.Linear(goal_size, 1024, bias=False)
            nn.init.zeros_(self.gate_inject.weight)
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None) -> ActionDistribution:
        trunk, head = self.primitive_net
        if self.pretrain_goal_size is None:
            h = trunk[0](torch.cat([state, goal], dim=-1))
        else:
            held = state.new_zeros(state.shape[0], self.pretrain_goal_size)
            h = trunk[0](torch.cat([state, held], dim=-1)) + self.gate_inject(goal)
        mean = head(trunk[1:](h))
        return ActionDistribution(mean, self.std.expand_as(mean))

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


def gaussian_kl_to_standard(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """(B,) KL(N(mean, diag std^2) || N(0, I)) of (B, Z) means and log standard deviations:
    0.5 sum_z (std^2 + mean^2 - 1 - 2 log std)."""
    return 0.5 * (torch.exp(2 * log_std) + mean ** 2 - 1.0 - 2 * log_std).sum(-1)


class LatentPolicy(nn.Module):
    """The paper's Latent Space model (E.7, after Merel et al.): an encoder to a diagonal Gaussian
    latent w (``latent_size``, 8), a policy pi(a | s, w) (a (1024, 512) ReLU MLP, fixed diagonal
    std), trained end to end by reparameterisation (w = mu_q + sigma_q * noise, the noise the PPO
    loop's) with ``beta`` KL(q || N(0, I)) added to the loss (Eq. 12's regulariser).

    ``encoder="goal"``: q(w | g), (256, 128), for pre-training; ``encoder="state_goal"``:
    q'(w | s, g), (1024, 512), the fresh encoder of a transfer task, trained over the pre-trained
    pi (``primitive_policy``)."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, latent_size: int = 8,
                 beta: float = 1e-4, std: float = 0.2, encoder: str = "goal"):
        super().__init__()
        if encoder not in ("goal", "state_goal"):
            raise ValueError(f"encoder must be 'goal' or 'state_goal', got {encoder!r}")
        self.noise_size, self.beta, self.encoder = latent_size, beta, encoder
        hidden, inputs = ([256, 128], goal_size) if encoder == "goal" else ([1024, 512], state_size + goal_size)
        self.gate_encoder = nn.Sequential(mlp([inputs, *hidden]), nn.Linear(hidden[-1], 2 * latent_size))
        self.primitive_policy = nn.Sequential(mlp([state_size + latent_size, 1024, 512]), nn.Linear(512, action_size))
        self.register_buffer("std", torch.full((action_size,), float(std)))
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def latent(self, state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The encoder's mean and log standard deviation (B, Z)."""
        x = goal if self.encoder == "goal" else torch.cat([state, goal], dim=-1)
        mean, log_std = self.gate_encoder(x).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise: torch.Tensor | None = None) -> ActionDistribution:
        mean, log_std = self.latent(state, goal)
        w = mean if noise is None else mean + log_std.exp() * noise
        action_mean = self.primitive_policy(torch.cat([state, w], dim=-1))
        penalty = self.beta * gaussian_kl_to_standard(mean, log_std).mean()
        return ActionDistribution(action_mean, self.std.expand_as(action_mean), penalty)

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


#: Control steps a hierarchical model's primitive acts once chosen: a walk cycle. The supplement
#: (E.4) gives "approximately 1 second, the equivalent of about 30 timesteps"; our control rate
#: is 30 Hz (``envs.base.DEFAULT_CONTROL_HZ``) and the bundled walk's cycle is 1.0 s
#: (``data_fixtures/gait.py``, ``Gait.cycle``), so 30 steps.
HOLD_STEPS = 30


class HierarchicalPolicy(HeldChoiceModel, nn.Module):
    """The paper's hierarchical model (E.4): k primitives pi_i(a | s), each its own Scratch-sized
    network (a (1024, 512) ReLU MLP on the state only, linear mean, fixed diagonal std),
    pre-trained by imitation of one clip each and frozen; a gating network w(s, g) ((1024, 512)
    ReLU, softmax over the k) picks one primitive, which then acts for ``hold`` control steps
    (a walk cycle, ``HOLD_STEPS``) or until the episode ends: a held choice (``held_choice``).
    PPO trains the gating over its discrete choice: a sample's log-probability is log w_c(s, g)
    where the choice c was made (plus the primitive's Gaussian, constant while it is frozen).

    The k networks are batched as (k, in, out) weights. Each primitive was trained under its own
    state normaliser; ``primitive_in_scale``/``primitive_in_shift`` (k, S) map the set's
    normalised state to each primitive's (fixed: identity for one primitive being pre-trained,
    set by ``hierarchical.assemble``). With k = 1 (pre-training one primitive) there is nothing to
    choose and no gating network."""

    def __init__(self, state_size: int, goal_size: int, action_size: int, k: int = 7, hold: int = HOLD_STEPS,
                 std: float = 0.2, obs_clip: float = 10.0):
        super().__init__()
        if k < 1 or hold < 1:
            raise ValueError(f"k and hold must be at least 1, got k={k}, hold={hold}")
        self.k, self.hold, self.action_size, self.obs_clip = k, hold, action_size, float(obs_clip)
        self.primitive_in_scale = nn.Parameter(torch.ones(k, state_size), requires_grad=False)
        self.primitive_in_shift = nn.Parameter(torch.zeros(k, state_size), requires_grad=False)
        sizes = [state_size, 1024, 512, action_size]   # Scratch's network, on the state only
        self.primitive_layers = len(sizes) - 1
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            weight, bias = torch.empty(k, a, b), torch.empty(k, b)
            for j in range(k):   # as nn.Linear initialises each network's layer
                layer = nn.Linear(a, b)
                weight[j], bias[j] = layer.weight.data.T, layer.bias.data
            self.register_parameter(f"primitive_w{i}", nn.Parameter(weight))
            self.register_parameter(f"primitive_b{i}", nn.Parameter(bias))
        self.register_buffer("std", torch.full((action_size,), float(std)))
        if k > 1:
            self.gate_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, k))
        self.value_net = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, 1))

    def primitives(self, state: torch.Tensor) -> torch.Tensor:
        """Means (B, k, A) of the k primitives: functions of the state only."""
        h = (state.unsqueeze(1) * self.primitive_in_scale + self.primitive_in_shift).clamp(-self.obs_clip, self.obs_clip)
        for i in range(self.primitive_layers):
            h = torch.einsum("bki,kio->bko", h, getattr(self, f"primitive_w{i}")) + getattr(self, f"primitive_b{i}")
            if i < self.primitive_layers - 1:
                h = torch.relu(h)
        return h

    def gate(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Log weights (B, k) of the softmax gating w(s, g)."""
        if self.k == 1:
            return state.new_zeros(state.shape[0], 1)
        return torch.log_softmax(self.gate_net(torch.cat([state, goal], dim=-1)), dim=-1)

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None,
                memory: torch.Tensor | None = None) -> HeldChoiceDistribution:
        """The distribution of this step given the held choice ``memory`` (B, 2) (None: every
        row at an episode's start): a new choice is due where none is held or it has acted for
        ``hold`` steps."""
        if memory is None:
            memory = self.initial_memory(state.shape[0], state.device)
        held, age = memory[:, 0].long(), memory[:, 1]
        end_prob = ((held < 0) | (age >= self.hold)).to(state.dtype)
        means = self.primitives(state)
        return HeldChoiceDistribution(self.gate(state, goal), end_prob, held, means, self.std.expand_as(means))

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.value_net(torch.cat([state, goal], dim=-1)).squeeze(-1)


class OptionCriticPolicy(HeldChoiceModel, nn.Module):
    """The paper's option-critic (E.5, after Bacon et al., for continuous actions), k options.
    Options (``primitive_*``, the state only): a (1024, 512) ReLU trunk on the state (our choice:
    the supplement gives no sizes; MOE's primitives'), per option linear heads for the intra-option
    Gaussian pi_w(a | s) (mean and log std) and the termination beta_w(s) (a sigmoid). The policy
    over options: epsilon-greedy on Q_Omega(s, g, w) (``gate_q``, (1024, 512) ReLU on (s, g), k
    outputs; epsilon 0.05 is ours). An option acts until its termination fires (``held_choice``).
    Trained by ``option_critic``'s losses (``rollout_loss``), not PPO's: Q_Omega is the critic
    (``critic_prefixes``: its step size is the value step size, Table 9's Q_Omega 1e-2); V(s, g)
    is max_w Q_Omega. Transfer trains a new Q_Omega over the fixed options."""

    critic_prefixes = ("gate_q",)

    def __init__(self, state_size: int, goal_size: int, action_size: int, k: int = 8,
                 termination_cost: float = 0.01, epsilon: float = 0.05, log_std_init: float = -1.0):
        super().__init__()
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.k, self.action_size = k, action_size
        self.termination_cost, self.epsilon = float(termination_cost), float(epsilon)
        self.primitive_trunk = mlp([state_size, 1024, 512])
        self.primitive_heads = nn.Parameter(torch.empty(k, 512, 2 * action_size))
        self.primitive_heads_bias = nn.Parameter(torch.zeros(k, 2 * action_size))
        self.primitive_term = nn.Parameter(torch.empty(k, 512))
        self.primitive_term_bias = nn.Parameter(torch.zeros(k))
        for i in range(k):
            nn.init.kaiming_uniform_(self.primitive_heads.data[i].T, a=5 ** 0.5)
        nn.init.kaiming_uniform_(self.primitive_term.data, a=5 ** 0.5)
        self.primitive_heads.data.mul_(0.01)  # start near zero mean
        self.primitive_heads_bias.data[:, action_size:] = log_std_init
        self.gate_q = nn.Sequential(mlp([state_size + goal_size, 1024, 512]), nn.Linear(512, k))

    def options(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Means and standard deviations (B, k, A) of the intra-option policies and the
        terminations beta (B, k) in (0, 1): functions of the state only."""
        h = self.primitive_trunk(state)
        out = torch.einsum("bi,kio->bko", h, self.primitive_heads) + self.primitive_heads_bias
        mean, log_std = out[..., :self.action_size], out[..., self.action_size:]
        beta = torch.sigmoid(h @ self.primitive_term.T + self.primitive_term_bias)
        return mean, torch.exp(log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)), beta

    def q(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Q_Omega(s, g, w) (B, k)."""
        return self.gate_q(torch.cat([state, goal], dim=-1))

    def forward(self, state: torch.Tensor, goal: torch.Tensor, noise=None,
                memory: torch.Tensor | None = None) -> HeldChoiceDistribution:
        """This step's distribution given the held option ``memory`` (B, 2) (None: an episode's
        start): the held option ends with probability beta_w(s), a new one is epsilon-greedy on
        Q_Omega."""
        if memory is None:
            memory = self.initial_memory(state.shape[0], state.device)
        held = memory[:, 0].long()
        means, stds, beta = self.options(state)
        end = torch.where(held < 0, torch.ones_like(beta[:, 0]), beta.gather(1, held.clamp(min=0).unsqueeze(-1))[:, 0])
        greedy = nn.functional.one_hot(self.q(state, goal).argmax(dim=-1), self.k).to(state.dtype)
        log_w = torch.log(self.epsilon / self.k + (1.0 - self.epsilon) * greedy)
        return HeldChoiceDistribution(log_w, end, held, means, stds)

    def value(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.q(state, goal).max(dim=-1).values

    def rollout_loss(self, batch: dict, gamma: float):
        """Bacon et al.'s losses of a minibatch (``option_critic.option_critic_losses``)."""
        from .option_critic import option_critic_losses
        return option_critic_losses(self, batch, gamma)


def build(name: str, state_size: int, goal_size: int, action_size: int, **options) -> nn.Module:
    """The policy called ``name`` (a key of ``config.POLICIES``: "mcp", "scratch", "finetune",
    "moe", "latent"), with its options (e.g. k for MCP and MOE)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}")
    cls = load(POLICIES[name])
    known = [p for p in inspect.signature(cls).parameters if p not in ("state_size", "goal_size", "action_size")]
    unknown = [o for o in options if o not in known]
    if unknown:
        raise ValueError(f"policy {name!r} has no option {', '.join(map(repr, unknown))}; its options: {', '.join(known)}")
    return cls(state_size, goal_size, action_size, **options)
