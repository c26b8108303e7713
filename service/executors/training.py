"""What every executor does with the trainer: one job's training call, and the figures it reports.

The local workers (local.py) and the Ray actors (ray_job.py) train a job the same way; only
where the files land and how the figures travel differ. Imports neither torch nor the trainer:
the caller passes the trainer module (``imitation.learning.transfer``), imported in the
process that trains.
"""
from __future__ import annotations

import math
from pathlib import Path

from imitation.learning.run_folder import RunFolder

# An iteration's figures as the store and the progress events keep them.
FIGURES = ("samples", "reward", "episode_length", "samples_per_s", "eta_s")


def finite(value):
    """``value`` if it is a finite number, else None (the store and JSON keep no NaN)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value if math.isfinite(value) else None
    return None


def iteration_figures(row: dict) -> dict:
    """The FIGURES of one row of the trainer's metrics (``on_iteration``'s argument)."""
    figures = {k: finite(row.get(k)) for k in FIGURES}
    figures["samples"] = int(row.get("samples") or 0)
    return figures


def final_figures(result: dict) -> dict:
    """What a finished job records of the trainer's result."""
    return {k: finite(result.get(k)) for k in ("samples", "reward", "episode_length")}


def train(trainer, request: dict, primitive_set: str | Path, out: Path, on_iteration, backend: str,
          device: str) -> dict:
    """Train job ``request`` (as stored) over ``primitive_set`` into run folder ``out``, resuming
    from its checkpoint when there is one; returns the trainer's result."""
    return trainer.train_transfer(
        request["task"], primitive_set, out, mode=request["mode"], budget=request["budget"],
        seed=request["seed"], preset=request["preset"], overrides=request["overrides"] or None,
        start=request.get("start", "default"),  # jobs queued before start existed
        resume=RunFolder(out).checkpoint.exists(), progress=False, on_iteration=on_iteration,
        backend=backend, device=device)
