"""``primo pretrain`` (MCP primitives, or a baseline, by imitation of a clip corpus; the Ant's on
the direction task) and ``primo eval`` (a trained run or a primitive set against a random-action
policy)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from pathlib import Path

from motion import characters
from primo.commands.arguments import add_training_device, parse_samples

CLIP_SUFFIXES = (".json", ".txt", ".bvh", ".npz")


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
        description="Train a policy (MCP by default) with PPO to imitate the clips on a character (the Ant, "
                    "which has no motion data, pre-trains on following directions in [0, 3 pi / 2] instead). "
                    "Writes OUT/metrics.csv (one row per iteration), OUT/learning_curve.png, OUT/tensorboard/ "
                    "(view with `tensorboard --logdir OUT` after `pip install tensorboard`), OUT/checkpoint.safetensors "
                    "(every checkpoint_every "
                    "samples, at the end and on Ctrl-C) and, for every model but scratch, the primitive set OUT/primitives/ "
                    "(primitives.safetensors, pretrain_gating.safetensors, manifest.json). --resume continues a "
                    "run exactly from its last checkpoint (a larger --budget extends it).")
    p.add_argument("--character", default="humanoid", choices=characters.NAMES,
                   help="character to train (default humanoid); ant trains on the direction task, without clips")
    p.add_argument("--clips", nargs="+", type=Path, default=[], metavar="DIR|FILE",
                   help="reference clips: files (.json/.txt keyframes, .bvh, .npz) or folders of them "
                        "(required but for the ant)")
    p.add_argument("--preset", default="mcp_humanoid",
                   help="hyperparameters: a preset name (the paper's MODEL_CHARACTER, e.g. mcp_humanoid, moe_biped, latent_trex; "
                        "ours fast, fast_ant for the Ant) or a TOML file "
                        "(default mcp_humanoid)")
    p.add_argument("--budget", type=parse_samples, help="samples to train for, e.g. 20M or 500k, rounded up to whole iterations (default: the preset's)")
    p.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/NAME (created if missing)")
    p.add_argument("--seed", type=int, help="random seed (default: the preset's, 0)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--init", metavar="SET",
                   help="start from this primitive set (a folder or bundled name, with its pre-training gating "
                        "network) instead of fresh weights, e.g. to go on pre-training the synthetic `humanoid` set "
                        "on your own motion capture; it must be of the character and the preset's model; the new "
                        "set's manifest records it (initialised_from)")
    p.add_argument("--licence", metavar="TEXT",
                   help="the terms the set's weights are under, written into its manifest's `licence` (weights "
                        "inherit the terms of the motion they were trained on: e.g. \"CC BY-NC 4.0 (Bandai Namco "
                        "Research Motion dataset)\"; default: none stated, or with --init the init set's, said to be inherited)")
    p.add_argument("--primitive-clips", nargs="+", metavar="CLIP[,CLIP...]",
                   help="a hierarchical preset's primitives: one comma-separated clip list per primitive (names of "
                        "--clips files, with or without suffix, or paths), each primitive trained on its list alone "
                        "for --budget samples into OUT/primitive_I/, then assembled into OUT/primitives/ (default: "
                        "one primitive per clip of --clips)")
    p.add_argument("--num-envs", type=int, help="parallel simulations (default: the preset's); batch = num_envs x steps_per_env")
    p.add_argument("--steps-per-env", type=int, help="steps per simulation per iteration (default: the preset's)")
    add_training_device(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the final metrics as one JSON object")
    p.set_defaults(run=run_pretrain)

    p = sub.add_parser(
        "eval", help="evaluate a pre-trained run, a primitive set or a transfer gating network, next to random actions",
        description="Play whole episodes of the pre-training task (imitation; direction for the Ant) with a "
                    "run's policy or a primitive set under its pre-training gating network, or of a transfer task "
                    "with a trained gating network over its primitives (--gating), deterministically (the mean "
                    "action), and with uniform random actions; report for each the mean reward per step, each "
                    "reward term, the mean episode length (control steps) and the fall rate (episodes ended by a "
                    "fall). Transfer tasks report the reward per step in [0, 1] (holdout: its normalised reward). "
                    "With --json, one line: {\"policy\": {...}, \"random\": {...}}.")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--run", dest="run_dir", type=Path, metavar="DIR",
                       help="a `primo pretrain` run folder (its checkpoint)")
    which.add_argument("--primitives", metavar="SET",
                       help="a primitive set: a folder (manifest.json + weights) or a bundled set's name")
    which.add_argument("--gating", type=Path, metavar="DIR",
                       help="a transfer gating artifact: the gating/ folder of a transfer run, or what `primo jobs "
                            "download` wrote (gating.safetensors + manifest.json)")
    p.add_argument("--primitive-set", metavar="SET",
                   help="with --gating: the primitive set it was trained over, a folder or bundled name (default: "
                        "the one its manifest names; its weights must match the manifest's SHA-256)")
    p.add_argument("--task", default=None,
                   help="the task (default: the run's or set's pre-training task, imitation or direction for the "
                        "Ant; with --gating, the artifact's transfer task); another one is refused")
    p.add_argument("--character", choices=characters.NAMES,
                   help="character (default: the run's or set's; another one is refused)")
    p.add_argument("--clips", nargs="+", type=Path, default=[], metavar="DIR|FILE",
                   help="reference clips to imitate: files or folders, as for pretrain (required but for the ant)")
    p.add_argument("--episodes", type=int, default=64, help="episodes per policy (default 64)")
    p.add_argument("--num-envs", type=int, default=32, help="parallel simulations (default 32)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and the random actions (default 0)")
    p.add_argument("--render", type=Path, metavar="OUT.png|.gif|.mp4",
                   help="also render the policy's first episode in environment 0")
    p.add_argument("--per-clip", action="store_true",
                   help="also play every clip once from its first frame (imitation) and report, per clip, the "
                        "seconds tracked before a fall or the clip's end (cyclic clips: the time limit) and the "
                        "reward per step while tracked")
    p.add_argument("--json", action="store_true", help="print one JSON line instead of a table")
    p.set_defaults(run=run_eval)


def run_eval(args) -> int:
    from imitation.envs import tasks
    from imitation.learning.evaluate import evaluate, load_primitive_set, load_run, random_actor, track_clips

    if args.episodes < 1 or args.num_envs < 1:
        raise ValueError("--episodes and --num-envs must be at least 1")
    if args.primitive_set is not None and args.gating is None:
        raise ValueError("--primitive-set goes with --gating (a set to evaluate on its own is --primitives SET)")
    clips = clip_files(args.clips) if args.clips else []
    if args.gating is not None:
        from imitation.learning.transfer import load_gating, per_step_in_unit_range
        if args.clips or args.per_clip:
            raise ValueError("--clips and --per-clip are for imitation; a gating network plays its transfer task")
        source = args.gating
        act, meta = load_gating(args.gating, args.primitive_set)
    else:
        source = args.run_dir if args.run_dir is not None else args.primitives
        act, meta = load_run(args.run_dir) if args.run_dir is not None else load_primitive_set(args.primitives)
    task = meta.get("task") or tasks.pretraining_task(meta["character"])
    make_env = lambda n=args.num_envs: tasks.make(task, meta["character"], n, args.seed, clips=clips)  # noqa: E731
    character = args.character or meta["character"]
    if character != meta["character"]:
        raise ValueError(f"{source} was trained on the {meta['character']}, not the {character}")
    if args.task not in (None, task):
        raise ValueError(f"--task {args.task}: {source} is for the {task} task")
    report = {}
    for name, actor_of in (("policy", lambda env: act), ("random", lambda env: random_actor(env.action_size, args.seed))):
        env = make_env()
        report[name] = evaluate(env, actor_of(env), args.episodes, record=bool(args.render) and name == "policy")
        if args.gating is not None:
            report[name] = per_step_in_unit_range(report[name])
        if args.per_clip and tasks.get(task).clips:
            per_clip_env = make_env(len(env.ref.names))
            report[name]["clips"] = track_clips(per_clip_env, actor_of(per_clip_env))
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
    names, extra = list(report["policy"]["terms"]), list(report["policy"]["diagnostics"])
    columns = "; ".join(f"{what} ({', '.join(keys)})" for what, keys in (("terms", names), ("diagnostics", extra)) if keys)
    print(f"{'':<8}{'reward/step':>12}{'episode len':>12}{'fall rate':>10}  {columns}")
    for name in ("policy", "random"):
        r = report[name]
        figures = [f"{r['terms'][k]:.3f}" for k in names] + [f"{r['diagnostics'][k]:.3f}" for k in extra]
        print(f"{name:<8}{r['mean_reward_per_step']:>12.3f}{r['mean_episode_length']:>12.1f}{r['fall_rate']:>10.2f}  "
              f"{', '.join(figures)}")
    if args.per_clip and tasks.get(task).clips:
        print("per clip, from its first frame (seconds tracked, * fell; reward per step while tracked):")
        for mine, theirs in zip(report["policy"]["clips"], report["random"]["clips"]):
            mark = lambda c: f"{c['seconds']:.1f}{'*' if c['fell'] else ''} {c['reward']:.3f}"  # noqa: E731
            length = "cyclic: played to the time limit" if mine["loop"] else f"of {mine['clip_seconds']:.1f} s"
            print(f"  {Path(mine['clip']).name:<44} policy {mark(mine):>12}  random {mark(theirs):>12}  {length}")
        whole = sum(not c["fell"] for c in report["policy"]["clips"])
        print(f"policy: {whole} of {len(report['policy']['clips'])} clips tracked to their end without a fall")
    if args.render:
        print(f"rendered the policy's first episode: {report['render']}")
    return 0


def run_pretrain(args) -> int:
    from imitation.learning.config import preset_from_argument
    from imitation.learning.pretrain import pretrain
    config = preset_from_argument(args.preset)
    overrides = {k: v for k, v in (("budget", args.budget), ("seed", args.seed), ("num_envs", args.num_envs),
                                   ("steps_per_env", args.steps_per_env)) if v is not None}
    config = dataclasses.replace(config, **overrides).validate()
    clips = clip_files(args.clips) if args.clips else []
    if args.licence is not None and not args.licence.strip():
        raise ValueError("--licence: empty (leave the flag out to state none)")
    if config.policy == "hierarchical":
        return pretrain_hierarchical_command(args, config, clips)
    if args.primitive_clips:
        raise ValueError(f"--primitive-clips: for a hierarchical preset; {args.preset} trains {config.policy}")
    if args.init is not None and args.licence is None:
        note_inherited_licence(args.init)
    result = pretrain(args.character, clips, config, args.out, resume=args.resume, progress=not args.no_progress,
                      licence=args.licence, init=args.init, backend=args.backend, device=args.device)
    if args.json:
        print(json.dumps(result, default=str))
        return 0
    print(f"trained {result['samples']} samples ({result['iteration']} iterations) into {args.out}: "
          f"reward/step {result.get('reward', float('nan')):.3f}, episode length {result.get('episode_length', float('nan')):.1f}")
    if result.get("primitives"):
        print(f"  primitive set: {result['primitives']}")
    return 0


def note_inherited_licence(init: str) -> None:
    """Say on stderr, before training, what terms a set started from ``init`` inherits when
    --licence is left out (the manifest records them: ``pretrain.derived_licence``)."""
    from imitation.learning.primitive_set import read_manifest
    try:
        terms = read_manifest(init).get("licence")
    except (OSError, ValueError):
        return  # pretrain refuses the set, naming why
    if terms:
        print(f"note: --init {init}: its weights are under \"{terms}\"; the new set's manifest says it inherits "
              f"them; state the terms of the new set (its clips' included) with --licence", file=sys.stderr)


def pretrain_hierarchical_command(args, config, clips) -> int:
    """``primo pretrain`` of a hierarchical preset: one primitive per clip list, then the set."""
    from imitation.learning.hierarchical import pretrain_hierarchical, primitive_clips
    if args.init is not None:
        raise ValueError("--init: a hierarchical model's primitives are each trained afresh on their clip list")
    result = pretrain_hierarchical(args.character, primitive_clips(clips, args.primitive_clips), config, args.out,
                                   resume=args.resume, progress=not args.no_progress, backend=args.backend,
                                   device=args.device, licence=args.licence)
    if args.json:
        print(json.dumps(result, default=str))
        return 0
    for i, r in enumerate(result["primitives"]):
        names = ", ".join(Path(c).name for c in r["clips"])
        print(f"primitive {i} ({names}): {r['samples']} samples, reward/step "
              f"{r['final_metrics'].get('reward', float('nan')):.3f}")
    print(f"trained {result['samples']} environment steps into {args.out}")
    if result["set"]:
        print(f"  primitive set: {result['set']}")
    return 0
