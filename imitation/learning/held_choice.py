"""A discrete choice held across environment steps: the one home of what the hierarchical model
(E.4: a gating network picks one of k primitives, which then acts for a walk cycle) and the
option-critic (E.5: an option acts until its termination fires) share.

Per environment the PPO loop carries a memory (N, 2), float: the held choice (-1: none yet) and
its age (control steps since it was made, the current one included). ``initial_memory`` is an
episode's start (nothing held: a choice is due); ``next_memory`` advances it after a step and
resets the environments whose episode ended. The loop stores each step's memory with its sample,
so the update re-evaluates the very distribution that acted.

At each step a model gives (``HeldChoiceDistribution``): the probability that the held choice
ends now (``end_prob`` (B,): the hierarchical model's 0 or 1 by age, the option-critic's
termination beta_w(s); 1 where nothing is held), the log-probabilities of a new choice (B, k),
and each choice's diagonal Gaussian action (B, k, A). A sample is (B, A + 2): the action, then
the choice and whether it was made at this step (``decided``, 0 or 1); the env takes the first
A columns. Its log-probability is the Gaussian's of the action under the choice plus, where a
choice was made, the log-probability of that choice: the likelihood of the gating's decision
(the termination itself is not part of it: the hierarchical model's is fixed, the
option-critic's is trained by its own gradient, ``option_critic``).
"""
from __future__ import annotations

import math

import numpy as np
import torch

#: Columns a sample adds after the action: the choice, and whether it was made at this step.
SAMPLE_EXTRA = 2
MEMORY_SIZE = 2


def initial_memory(n: int, device: torch.device | str | None = None) -> torch.Tensor:
    """(n, 2) memory of environments at an episode's start: no choice held (-1), age 0."""
    memory = torch.zeros(n, MEMORY_SIZE, device=device)
    memory[:, 0] = -1.0
    return memory


def next_memory(memory: torch.Tensor, sample: torch.Tensor, done: torch.Tensor | np.ndarray) -> torch.Tensor:
    """The memory (N, 2) after a step that drew ``sample`` (N, A + 2) from ``memory``; ``done``
    (N,) bool: the environments whose episode ended at this step (autoreset), back to
    ``initial_memory``. A choice made at this step has age 1, a kept one ages by 1."""
    choice, decided = sample[:, -2], sample[:, -1] > 0.5
    age = torch.where(decided, torch.ones_like(memory[:, 1]), memory[:, 1] + 1.0)
    out = torch.stack([choice, age], dim=-1)
    done = torch.as_tensor(done, dtype=torch.bool, device=out.device)
    return torch.where(done.unsqueeze(-1), initial_memory(len(out), out.device), out)


class HeldChoiceDistribution:
    """The action distribution of a model with a held choice (see the module's docstring):
    ``log_weights`` (B, k) of a new choice, normalised; ``end_prob`` (B,) in [0, 1]; ``held``
    (B,) long, the held choice (-1: none, then ``end_prob`` must be 1); ``means`` and ``stds``
    (B, k, A), each choice's Gaussian."""

    penalty = 0.0

    def __init__(self, log_weights: torch.Tensor, end_prob: torch.Tensor, held: torch.Tensor,
                 means: torch.Tensor, stds: torch.Tensor):
        self.log_weights, self.end_prob, self.held = log_weights, end_prob, held
        self.means, self.stds = means, stds

    def _gaussian(self, choice: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        rows = torch.arange(len(choice), device=choice.device)
        return self.means[rows, choice], self.stds[rows, choice]

    def _held_or(self, decided: torch.Tensor, new: torch.Tensor) -> torch.Tensor:
        return torch.where(decided, new, self.held.clamp(min=0))

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, A + 2): whether the held choice ends (u < end_prob, u uniform), a new choice drawn
        from the weights where it does, then an action from the choice's Gaussian."""
        u = torch.rand(self.end_prob.shape, generator=generator, dtype=self.end_prob.dtype, device=self.end_prob.device)
        decided = u < self.end_prob
        new = torch.multinomial(self.log_weights.exp(), 1, generator=generator).squeeze(-1)
        choice = self._held_or(decided, new)
        mean, std = self._gaussian(choice)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        return self._join(mean + std * noise, choice, decided)

    def mode(self) -> torch.Tensor:
        """(B, A + 2), deterministic: the held choice ends where end_prob >= 0.5, the most probable
        choice is taken, and its mean action."""
        decided = self.end_prob >= 0.5
        choice = self._held_or(decided, self.log_weights.argmax(dim=-1))
        return self._join(self._gaussian(choice)[0], choice, decided)

    @property
    def mean(self) -> torch.Tensor:
        """The deterministic action (B, A) (``mode``'s)."""
        return self.mode()[:, :-SAMPLE_EXTRA]

    @staticmethod
    def _join(action: torch.Tensor, choice: torch.Tensor, decided: torch.Tensor) -> torch.Tensor:
        return torch.cat([action, choice.unsqueeze(-1).to(action.dtype), decided.unsqueeze(-1).to(action.dtype)], -1)

    def log_prob(self, sample: torch.Tensor) -> torch.Tensor:
        """(B,) log N(action; mu_c, sigma_c) + decided * log w_c of a sample (B, A + 2)."""
        action, choice, decided = sample[:, :-SAMPLE_EXTRA], sample[:, -2].long(), sample[:, -1]
        mean, std = self._gaussian(choice)
        var = std ** 2
        gaussian = (-0.5 * ((action - mean) ** 2 / var + torch.log(2 * math.pi * var))).sum(-1)
        return gaussian + decided * self.log_weights.gather(1, choice.unsqueeze(-1)).squeeze(-1)

    def entropy(self) -> torch.Tensor:
        """(B,) the expected entropy of this step's decision and action: end_prob times the new
        choice's entropy plus the action's, under a new choice (weighted) or the held one."""
        w = self.log_weights.exp()
        per_choice = (0.5 * torch.log(2 * math.pi * math.e * self.stds ** 2)).sum(-1)   # (B, k)
        held = per_choice.gather(1, self.held.clamp(min=0).unsqueeze(-1)).squeeze(-1)
        new = (w * (per_choice - self.log_weights)).sum(-1)
        return self.end_prob * new + (1.0 - self.end_prob) * held


class HeldChoiceModel:
    """What a model with a held choice adds to the PPO loop's contract (a mixin of
    ``policies``' classes): ``memory_size`` and ``sample_extra`` (the loop's buffers),
    ``initial_memory`` and ``next_memory``; its ``forward(state, goal, noise, memory)``
    returns a ``HeldChoiceDistribution``."""

    memory_size = MEMORY_SIZE
    sample_extra = SAMPLE_EXTRA

    @staticmethod
    def initial_memory(n: int, device: torch.device | str | None = None) -> torch.Tensor:
        return initial_memory(n, device)

    @staticmethod
    def next_memory(memory: torch.Tensor, sample: torch.Tensor, done) -> torch.Tensor:
        return next_memory(memory, sample, done)

