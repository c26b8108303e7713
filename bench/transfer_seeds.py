"""The README's heading figure over several seeds: mean and spread, not one run.

For each seed, ``train_transfer(TASK, SET, OUT/seed_S, budget=B, seed=S)`` (mode ``gating``,
preset ``fast_transfer``, as the README's heading run), then the README's evaluation:
``evaluate_gating(OUT/seed_S/gating, episodes=32, num_envs=16, seed=1, random_baseline=True)``.
Prints each seed's reward per step, episode length, fall rate and speed along the heading, then
their mean and sample standard deviation (ddof=1), the machine and the versions it ran under.
Random actions are the same for every seed (the evaluation's seed is fixed): they are printed
once, from the first seed. A seed whose folder already holds a finished run (``gating/``) is
evaluated, not trained again: seeds can train in parallel (one process each, ``--seeds S``),
then one run over all of them gathers the figures.

Run from the repository root (1M steps per seed: about 6 min each on a quiet 2-core machine):
    .venv/bin/python bench/transfer_seeds.py --budget 1000000 --seeds 0 1 2 --out runs/heading_seeds
"""
import argparse
import json
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

import numpy as np  # noqa: E402

from imitation.learning.run_folder import RunFolder  # noqa: E402
from imitation.learning.transfer import evaluate_gating, train_transfer  # noqa: E402

FIGURES = ("reward_per_step", "episode_length", "fall_rate", "speed_along")


def figures(report: dict) -> dict:
    """The README's columns from one ``evaluate_gating`` report."""
    return {"reward_per_step": report["mean_reward_per_step"],
            "episode_length": report["mean_episode_length"],
            "fall_rate": report["fall_rate"],
            "speed_along": report["diagnostics"].get("speed_along", float("nan"))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="heading")
    parser.add_argument("--primitive-set", default="humanoid")
    parser.add_argument("--budget", type=positive_int, default=1_000_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("runs/transfer_seeds"))
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument("--resume", action="store_true",
                        help="continue a seed's unfinished run from its checkpoint (exact resume: the same "
                             "figures as an uninterrupted run)")
    args = parser.parse_args(argv)

    runs = {}
    random = None
    for seed in args.seeds:
        out = args.out / f"seed_{seed}"
        artifact, minutes = RunFolder(out).gating, None
        if (artifact / "manifest.json").is_file():
            trained = json.loads((artifact / "manifest.json").read_text())
            if (trained["task"], trained["seed"], trained["budget"]) != (args.task, seed, args.budget):
                parser.error(f"{artifact}: a run of {trained['task']}, seed {trained['seed']}, budget "
                             f"{trained['budget']}, not this one")
            samples = trained["samples"]
        else:
            start = time.perf_counter()
            result = train_transfer(args.task, args.primitive_set, out, budget=args.budget, seed=seed,
                                    resume=args.resume and RunFolder(out).checkpoint.is_file())
            minutes = (time.perf_counter() - start) / 60
            samples = result["samples"]
        report = evaluate_gating(artifact, episodes=32, num_envs=16, seed=1, random_baseline=random is None)
        if random is None:
            random = figures(report["random"])
        runs[seed] = {**figures(report), "samples": samples, "minutes": minutes}
        took = "trained before" if minutes is None else f"{minutes:.1f} min"
        print(f"seed {seed}: " + ", ".join(f"{k} {runs[seed][k]:.3f}" for k in FIGURES)
              + f" ({samples:,} steps, {took})", flush=True)
    if len(args.seeds) < 2:
        return 0

    table = np.array([[runs[s][k] for k in FIGURES] for s in args.seeds])
    mean, std = table.mean(axis=0), table.std(axis=0, ddof=1)
    summary = {k: {"mean": float(m), "std": float(d)} for k, m, d in zip(FIGURES, mean, std)}
    info = machine_info("mujoco", "torch")
    print(f"{args.task} over {args.primitive_set}, budget {args.budget:,}, seeds {args.seeds}:")
    for k in FIGURES:
        print(f"  {k}: {summary[k]['mean']:.3f} ± {summary[k]['std']:.3f} (sample std over "
              f"{len(args.seeds)} seeds); random actions {random[k]:.3f}")
    print("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    if args.json:
        print(json.dumps({"task": args.task, "primitive_set": args.primitive_set, "budget": args.budget,
                          "seeds": {str(s): r for s, r in runs.items()}, "summary": summary,
                          "random": random, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
