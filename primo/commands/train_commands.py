"""``primo pretrain`` (MCP primitives, or a baseline, by imitation of a clip corpus) and
``primo eval`` (a trained run against a random-action policy)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

from motion import characters

CLIP_SUFFIXES = (".json", ".txt", ".bvh", ".npz")


def parse_samples(text: str) -> int:
    """A sample count: 20M, 500k, 1.5M, 2e6 or 4096."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kKmMgG]?)\s*", str(text))
    if not m:
        raise argparse.ArgumentTypeError(f"not a sample count: {text!r} (e.g. 20M, 500k, 4096)")
    scale = {"": 1, "k": 10 ** 3, "m": 10 ** 6, "g": 10 ** 9}[m.group(2).lower()]
    value = int(round(float(m.group(1)) * scale))
    if value < 1:
        raise argparse.ArgumentTypeError(f"sample count must be at least 1, got {text!r}")
    return value


def clip_files(paths: list[Path]) -> list[Path]:
    """Files as given; a folder stands for its clip files (.json, .txt, .bvh, .npz), sorted."""
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in CLIP_SUFFIXES and f.is_file())
            if not found:
                raise ValueError(f"{p}: no clip files ({', '.join(CLIP_SUFFIXES)}) in this folder")
            files += found
        elif p.exists():
            files.append(p)
        else:
            raise ValueError(f"{p}: no such clip file or folder")
    return files


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pretrain", help="pre-train MCP motor primitives by imitation of a clip corpus (PPO)",
        description="Train a policy (MCP by default) with PPO to imitate the clips on a character. Writes OUT/"
                    "metrics.csv (one row per iteration), OUT/learning_curve.png, OUT/checkpoint.safetensors "
                    "(every checkpoint_every samples, at the end and on Ctrl-C) and, for MCP, the primitive set "
                    "OUT/primitives/ (primitives.safetensors + manifest.json). --resume continues a run exactly "
                    "from its last checkpoint.")
    p.add_argument("--character", default="humanoid", choices=[c for c in characters.NAMES if c != "ant"],
                   help="character to train (default humanoid)")
    p.add_argument("--clips", nargs="+", type=Path, required=True, metavar="DIR|FILE",
                   help="reference clips: files (.json/.txt keyframes, .bvh, .npz) or folders of them")
    p.add_argument("--preset", default="mcp_humanoid",
                   help="hyperparameters: a preset name (mcp_humanoid, scratch_humanoid, fast) or a TOML file "
                        "(default mcp_humanoid)")
    p.add_argument("--budget", type=parse_samples, help="samples to train for, e.g. 20M or 500k, rounded up to whole iterations (default: the preset's)")
    p.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/NAME (created if missing)")
    p.add_argument("--seed", type=int, help="random seed (default: the preset's, 0)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--num-envs", type=int, help="parallel simulations (default: the preset's); batch = num_envs x steps_per_env")
    p.add_argument("--steps-per-env", type=int, help="steps per simulation per iteration (default: the preset's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the final metrics as one JSON object")
    p.set_defaults(run=run_pretrain)

    p = sub.add_parser(
        "eval", help="evaluate a pre-trained run on the imitation task, next to a random-action policy",
        description="Play whole episodes of the imitation task with a run's policy (deterministic: its mean "
                    "action) and with uniform random actions, and report for each the mean reward per step, each "
                    "reward term, the mean episode length (control steps) and the fall rate (episodes ended by a "
                    "fall). With --json, one line: {\"policy\": {...}, \"random\": {...}}.")
    p.add_argument("--run", dest="run_dir", type=Path, required=True, metavar="DIR",
                   help="a `primo pretrain` run folder (its checkpoint)")
    p.add_argument("--task", default="imitation", choices=("imitation",), help="the task (default imitation)")
    p.add_argument("--character", choices=[c for c in characters.NAMES if c != "ant"],
                   help="character (default: the run's; another one is refused)")
    p.add_argument("--clips", nargs="+", type=Path, required=True, metavar="DIR|FILE",
                   help="reference clips to imitate: files or folders, as for pretrain")
    p.add_argument("--episodes", type=int, default=64, help="episodes per policy (default 64)")
    p.add_argument("--num-envs", type=int, default=32, help="parallel simulations (default 32)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and the random actions (default 0)")
    p.add_argument("--render", type=Path, metavar="OUT.png|.gif|.mp4",
                   help="also render the policy's first episode in environment 0")
    p.add_argument("--json", action="store_true", help="print one JSON line instead of a table")
    p.set_defaults(run=run_eval)


def run_eval(args) -> int:
    from imitation import ImitationEnv
    from imitation.evaluate import evaluate, load_run, random_actor

    if args.episodes < 1 or args.num_envs < 1:
        raise ValueError("--episodes and --num-envs must be at least 1")
    act, meta = load_run(args.run_dir)
    character = args.character or meta["character"]
    if character != meta["character"]:
        raise ValueError(f"{args.run_dir} was trained on the {meta['character']}, not the {character}")
    clips = clip_files(args.clips)
    report = {}
    for name, actor_of in (("policy", lambda env: act), ("random", lambda env: random_actor(env.action_size, args.seed))):
        env = ImitationEnv(character, clips, num_envs=args.num_envs, seed=args.seed)
        report[name] = evaluate(env, actor_of(env), args.episodes, record=bool(args.render) and name == "policy")
    qpos = report["policy"].pop("qpos", None)
    if args.render:
        from motion import render
        render.check_rendering()
        frames = render.render_frames(env.sim.character, qpos)
        kind, where = render.save(frames, args.render, fps=env.sim.control_hz)
        report["render"] = str(where)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{'':<8}{'reward/step':>12}{'episode len':>12}{'fall rate':>10}  terms (pose, vel, end, com)")
    for name in ("policy", "random"):
        r = report[name]
        t = r["terms"]
        print(f"{name:<8}{r['mean_reward_per_step']:>12.3f}{r['mean_episode_length']:>12.1f}{r['fall_rate']:>10.2f}  "
              f"{t['pose']:.3f}, {t['vel']:.3f}, {t['end']:.3f}, {t['com']:.3f}")
    if args.render:
        print(f"rendered the policy's first episode: {report['render']}")
    return 0


def run_pretrain(args) -> int:
    from imitation.ppo import load_preset, train
    config = load_preset(args.preset)
    overrides = {k: v for k, v in (("budget", args.budget), ("seed", args.seed), ("num_envs", args.num_envs),
                                   ("steps_per_env", args.steps_per_env)) if v is not None}
    config = dataclasses.replace(config, **overrides).validate()
    clips = clip_files(args.clips)
    result = train(args.character, clips, config, args.out, resume=args.resume, progress=not args.no_progress)
    if args.json:
        print(json.dumps(result, default=str))
        return 0
    print(f"trained {result['samples']} samples ({result['iteration']} iterations) into {args.out}: "
          f"reward/step {result.get('reward', float('nan')):.3f}, episode length {result.get('episode_length', float('nan')):.1f}")
    if result.get("primitives"):
        print(f"  primitive set: {result['primitives']}")
    return 0
