"""``primo pretrain``: pre-train MCP primitives (or a baseline) by imitation of a clip corpus."""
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
