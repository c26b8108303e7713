"""Learning curves of several training runs in one PNG: reward per step against samples and
against wall time, and a third metrics.csv column (``--panel``: episode length unless told,
e.g. entropy) against samples, from each run's metrics.csv. A run given as
``DIR,DIR,...`` is one configuration over seeds: its mean, with a ±1 sample-std band.

    python examples/compare_runs.py runs/fast_walk_s0,runs/fast_walk_s1,runs/fast_walk_s2 \
        runs/paper_walk_s0,runs/paper_walk_s1,runs/paper_walk_s2 --labels fast mcp_humanoid \
        --max-samples 1.5M --out docs/images/preset_comparison.png

Wall time is the sum of each iteration's time (samples / samples_per_s), so pauses and resumes
do not count; over seeds, the mean of theirs.
"""
from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from imitation.learning.run_folder import RunFolder  # noqa: E402
from imitation.learning.runlog import read_metrics  # noqa: E402
from primo.commands.arguments import parse_samples  # noqa: E402
from primo.files import atomic_write_bytes  # noqa: E402


def read_curves(run: Path, max_samples: int | None, panel: str = "episode_length") -> dict[str, np.ndarray]:
    """One run's samples, wall time (min), reward per step and the ``panel`` column, per iteration."""
    rows = read_metrics(RunFolder(run).metrics)
    rows = [r for r in rows if max_samples is None or r["samples"] <= max_samples]
    if not rows:
        raise SystemExit(f"compare_runs: {RunFolder(run).metrics}: no rows")
    if panel not in rows[0]:
        raise SystemExit(f"compare_runs: {RunFolder(run).metrics}: no column {panel!r} (--panel); it has "
                         f"{', '.join(rows[0])}")
    samples = np.array([r["samples"] for r in rows], dtype=float)
    batch = np.diff(samples, prepend=0.0)
    return {"samples": samples, "wall": np.cumsum(batch / np.array([r["samples_per_s"] for r in rows]) / 60),
            "reward": np.array([r["reward"] for r in rows]), "panel": np.array([r[panel] for r in rows], dtype=float)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders (each with a metrics.csv); DIR,DIR,... for one "
                                           "configuration over seeds")
    p.add_argument("--labels", nargs="+", help="one label per run or group (default: the first folder's name)")
    p.add_argument("--max-samples", type=parse_samples, help="plot each run up to this many samples")
    p.add_argument("--panel", default="episode_length", metavar="COLUMN",
                   help="the third panel's metrics.csv column, against samples (default episode_length; e.g. "
                        "entropy, approx_kl)")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = p.parse_args()
    groups = [[Path(d) for d in g.split(",") if d] for g in args.runs]
    labels = args.labels or [g[0].name for g in groups]
    if len(labels) != len(groups):
        p.error("give one --labels entry per run or group")
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import EngFormatter
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for group, label in zip(groups, labels):
        curves = [read_curves(run, args.max_samples, args.panel) for run in group]
        n = min(len(c["samples"]) for c in curves)  # seeds of one preset share the iteration size
        for run, c in zip(group, curves):  # averaged by iteration: the iterations must be the same samples
            if not np.array_equal(c["samples"][:n], curves[0]["samples"][:n]):
                raise SystemExit(f"compare_runs: {RunFolder(run).metrics}: its iterations are not at the samples of "
                                 f"{RunFolder(group[0]).metrics}'s; a group is one configuration over seeds")
        stack = {k: np.stack([c[k][:n] for c in curves]) for k in curves[0]}
        mean = {k: v.mean(axis=0) for k, v in stack.items()}
        std = {k: v.std(axis=0, ddof=1) if len(group) > 1 else np.zeros(n) for k, v in stack.items()}
        for ax, x, y in ((axes[0], "samples", "reward"), (axes[1], "wall", "reward"), (axes[2], "samples", "panel")):
            line, = ax.plot(mean[x], mean[y], label=f"{label} ({len(group)} seed{'s' * (len(group) > 1)})")
            if len(group) > 1:
                ax.fill_between(mean[x], mean[y] - std[y], mean[y] + std[y], color=line.get_color(), alpha=0.2)
        first, last = stack["reward"][:, :10].mean(axis=1), stack["reward"][:, -10:].mean(axis=1)
        spread = (lambda v: f"{v.mean():.3f} ± {v.std(ddof=1):.3f}") if len(group) > 1 else (lambda v: f"{v[0]:.3f}")
        print(f"{label}: {int(mean['samples'][-1])} samples in {mean['wall'][-1]:.1f} min of iterations "
              f"({len(group)} run{'s' * (len(group) > 1)}); reward/step first 10 {spread(first)}, last 10 {spread(last)}")
    for ax, (x, y) in zip(axes, (("samples", "reward / step"), ("wall time (min)", "reward / step"),
                                 ("samples", "episode length (steps)" if args.panel == "episode_length"
                                  else args.panel))):
        ax.set_xlabel(x), ax.set_ylabel(y), ax.legend(fontsize=8)
    for ax in (axes[0], axes[2]):
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 200k, 1M
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    atomic_write_bytes(args.out, buf.getvalue())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
