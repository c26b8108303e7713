"""The README's transfer figures over several seeds: mean and spread, not one run.

For each seed, ``train_transfer(TASK, SET, OUT/seed_S, budget=B, seed=S, start=START)`` (mode
``gating``, preset ``fast_transfer``, as the README's runs), then the README's evaluation:
``evaluate_gating(OUT/seed_S/gating, episodes=32, num_envs=16, seed=1, random_baseline=True)``
(episodes start as the task defines, whatever the training start). Prints each seed's reward per
step, episode length, fall rate and the task's diagnostics (heading: speed along the heading;
carry, dribble: the object's progress towards the target, m; carry: the fraction of steps the box
is held), then their mean and sample standard deviation (ddof=1), the machine and the versions
it ran under.
Random actions are the same for every seed (the evaluation's seed is fixed): they are printed
once, from the first seed. A seed whose folder already holds a finished run (``gating/``) is
evaluated, not trained again: seeds can train in parallel (one process each, ``--seeds S``),
then one run over all of them gathers the figures. The logic is ``imitation.learning.comparison``'s
(``ensure_run``, ``evaluate_run``: the evaluation is kept in each seed's ``evaluation.json``,
``mean_std``), as ``primo compare``'s; ``primo compare OUT/seed_*`` tabulates the same runs.

Run from the repository root (1M steps per seed: about 6 min each on a quiet 2-core machine):
    .venv/bin/python bench/transfer_seeds.py --budget 1000000 --seeds 0 1 2 --out runs/heading_seeds
"""
import argparse
import json
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

from imitation.learning import comparison  # noqa: E402  (the seed-sweep logic's home)
from imitation.learning.run_folder import RunFolder  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="heading", help="a transfer task (heading, carry, dribble, holdout)")
    parser.add_argument("--primitive-set", default="humanoid", help="a bundled set's name or a set folder")
    parser.add_argument("--start", choices=("default", "reference"), default="default",
                        help="where training episodes start: the standing pose, or reference states of the "
                             "set's corpus")
    parser.add_argument("--budget", type=positive_int, default=1_000_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("runs/transfer_seeds"))
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument("--resume", action="store_true",
                        help="continue a seed's unfinished run from its checkpoint (exact resume: the same "
                             "figures as an uninterrupted run)")
    args = parser.parse_args(argv)

    spec = comparison.EvalSpec()   # the README's: 32 episodes, 16 environments, seed 1
    runs, random, columns = {}, None, []
    for seed in args.seeds:
        out = args.out / f"seed_{seed}"
        folder = RunFolder(out)
        if not args.resume and folder.checkpoint.is_file() and not folder.gating.is_dir():
            parser.error(f"{out}: an unfinished run: pass --resume to continue it")
        request = comparison.Request(args.task, args.primitive_set, seed, args.budget, start=args.start)
        try:
            run, minutes = comparison.ensure_run(request, out)
        except ValueError as e:
            parser.error(str(e))
        evaluation = comparison.evaluate_run(run, spec)
        if random is None:
            random = evaluation["random"]
        runs[seed] = {**evaluation["policy"], "samples": run.samples, "minutes": minutes}
        columns = list(evaluation["policy"])
        took = "trained before" if minutes is None else f"{minutes:.1f} min"
        print(f"seed {seed}: " + ", ".join(f"{k} {runs[seed][k]:.3f}" for k in columns)
              + f" ({run.samples:,} steps, {took})", flush=True)
    if len(args.seeds) < 2:
        return 0

    summary = {}
    for k in columns:
        mean, std = comparison.mean_std([runs[s][k] for s in args.seeds])
        summary[k] = {"mean": mean, "std": std}
    info = machine_info("mujoco", "torch")
    print(f"{args.task} over {args.primitive_set} (start {args.start}), budget {args.budget:,}, seeds {args.seeds}:")
    for k in columns:
        print(f"  {k}: {summary[k]['mean']:.3f} ± {summary[k]['std']:.3f} (sample std over "
              f"{len(args.seeds)} seeds); random actions {random[k]:.3f}")
    print("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    if args.json:
        print(json.dumps({"task": args.task, "primitive_set": args.primitive_set, "budget": args.budget,
                          "start": args.start,
                          "seeds": {str(s): r for s, r in runs.items()}, "summary": summary,
                          "random": random, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
