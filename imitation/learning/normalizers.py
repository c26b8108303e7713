"""Observation normalisation: running mean and variance (``RunningNorm``), saved with a
checkpoint or a primitive set as ``PREFIX.mean``/``var``/``count``."""
from __future__ import annotations

import torch
from torch import nn

from .checkpoints import prefixed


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
