"""The run folder: where a training run (pre-training, a transfer run, a service job) keeps its
files. Every writer and reader of a run's files goes through ``RunFolder``; no other module
spells these names. Imports neither torch nor MuJoCo (the job service's API process serves the
files).

    OUT/checkpoint.safetensors   the last checkpoint (exact resume)
    OUT/metrics.csv              one row per PPO iteration
    OUT/learning_curve.png       reward and episode length over samples
    OUT/tensorboard/             TensorBoard event files
    OUT/primitives/              pre-training of MCP: the exported primitive set
    OUT/gating/                  a transfer run: the gating artifact (gating.safetensors,
                                 manifest.json, and in mode gating+primitives primitives.safetensors)
    OUT/evaluation.json          a transfer run: its evaluation (``comparison.evaluate_run``)
"""
from __future__ import annotations

from pathlib import Path

CHECKPOINT = "checkpoint.safetensors"
METRICS = "metrics.csv"
LEARNING_CURVE = "learning_curve.png"
TENSORBOARD = "tensorboard"
PRIMITIVES = "primitives"
GATING = "gating"
EVALUATION = "evaluation.json"
#: The gating artifact's files (in ``GATING``).
GATING_WEIGHTS, GATING_MANIFEST, GATING_PRIMITIVES = "gating.safetensors", "manifest.json", "primitives.safetensors"


class RunFolder:
    """The files of the run in ``path`` (nothing is created here)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    @property
    def checkpoint(self) -> Path:
        return self.path / CHECKPOINT

    @property
    def metrics(self) -> Path:
        return self.path / METRICS

    @property
    def learning_curve(self) -> Path:
        return self.path / LEARNING_CURVE

    @property
    def tensorboard(self) -> Path:
        return self.path / TENSORBOARD

    @property
    def primitives(self) -> Path:
        return self.path / PRIMITIVES

    @property
    def gating(self) -> Path:
        return self.path / GATING

    @property
    def evaluation(self) -> Path:
        return self.path / EVALUATION
