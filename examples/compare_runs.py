"""Learning curves of several training runs in one PNG: reward per step and episode length
against samples and against wall time, from each run's metrics.csv.

    python examples/compare_runs.py runs/fast_walk runs/paper_walk --labels fast mcp_humanoid \
        --max-samples 1.5M --out docs/images/preset_comparison.png

Wall time is the sum of each iteration's time (samples / samples_per_s), so pauses and resumes
do not count.
"""
from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from imitation.learning.run_folder import RunFolder  # noqa: E402
from imitation.learning.runlog import read_metrics  # noqa: E402
from primo.commands.arguments import parse_samples  # noqa: E402
from primo.files import atomic_write_bytes  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders (each with a metrics.csv)")
    p.add_argument("--labels", nargs="+", help="one label per run (default: the folder names)")
    p.add_argument("--max-samples", type=parse_samples, help="plot each run up to this many samples")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = p.parse_args()
    labels = args.labels or [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        p.error("give one --labels entry per run")
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for run, label in zip(args.runs, labels):
        rows = read_metrics(RunFolder(run).metrics)
        if not rows:
            raise SystemExit(f"compare_runs: {RunFolder(run).metrics}: no rows")
        rows = [r for r in rows if args.max_samples is None or r["samples"] <= args.max_samples]
        samples = [r["samples"] for r in rows]
        batch = [b - a for a, b in zip([0] + samples[:-1], samples)]
        wall, elapsed = [], 0.0
        for b, r in zip(batch, rows):
            elapsed += b / r["samples_per_s"] / 60
            wall.append(elapsed)
        reward = [r["reward"] for r in rows]
        axes[0].plot(samples, reward, label=label)
        axes[1].plot(wall, reward, label=label)
        axes[2].plot(samples, [r["episode_length"] for r in rows], label=label)
        print(f"{label}: {samples[-1]} samples in {elapsed:.1f} min of iterations; reward/step first 10 "
              f"{sum(reward[:10]) / len(reward[:10]):.3f}, last 10 {sum(reward[-10:]) / len(reward[-10:]):.3f}")
    for ax, (x, y) in zip(axes, (("samples", "reward / step"), ("wall time (min)", "reward / step"),
                                 ("samples", "episode length (steps)"))):
        ax.set_xlabel(x), ax.set_ylabel(y), ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    atomic_write_bytes(args.out, buf.getvalue())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
