"""A run's logs: ``metrics.csv`` (one row per iteration), the learning curve (PNG) and
TensorBoard scalars. Imports neither torch nor MuJoCo (the job service reads metrics)."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from primo.files import atomic_open, atomic_write_bytes

#: The PPO update's figures, means over its minibatches, in every metrics row.
UPDATE_STATS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")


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
    from matplotlib.ticker import EngFormatter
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
    for ax in (a, b):  # 200k, 1M: plain integers run into each other past a few hundred thousand
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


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
