"""``primo transfer`` (train a transfer task over a pre-trained primitive set, then evaluate it)
and ``primo compare`` (finished transfer runs over seeds as a Table-2-style table and Figure 9's
learning curves). The seed-sweep logic lives in ``imitation.learning.comparison``."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from primo.commands.arguments import add_training_device, key_value, parse_samples

# A FieldError's field -> the flag that set it, so that the error names what the user typed.
FLAGS = {"task": "--task", "primitive_set": "--primitive-set", "mode": "--mode", "budget": "--budget",
         "seed": "--seed", "preset": "--preset", "start": "--start", "overrides": "--override"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "transfer", help="train a transfer task over a pre-trained primitive set, then evaluate it",
        description="Train a fresh gating network (with mode gating+primitives the primitives too) for a transfer "
                    "task over a pre-trained primitive set of any model (mcp, moe, latent, finetune, hierarchical, option_critic; or Scratch on "
                    "the task itself, --from scratch:CHARACTER), with PPO, for "
                    "--budget environment steps into --out: OUT/metrics.csv, OUT/learning_curve.png, "
                    "OUT/tensorboard/, OUT/checkpoint.safetensors (exact resume) and the artifact OUT/gating/. "
                    "Then evaluate it as the README does (deterministic actions, --episodes episodes in --eval-envs "
                    "environments, seed 1) next to uniform random actions, print the figures and keep them in "
                    "OUT/evaluation.json (what `primo compare` reads). The character and the model are the set's.")
    p.add_argument("--task", required=True, help="a transfer task: heading, carry, dribble (humanoid, biped, trex), "
                                                 "holdout (ant)")
    p.add_argument("--primitive-set", "--from", dest="primitive_set", required=True, metavar="SET",
                   help="the pre-trained set: a bundled set's name (humanoid, biped, ant), a set folder, or a "
                        "`primo pretrain` run folder (its primitives/); or scratch:CHARACTER for Scratch, trained on "
                        "the task itself (preset scratch_CHARACTER, the paper's Table 6, unless --preset names a "
                        "scratch preset; no --mode or --start)")
    p.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/NAME (created if missing)")
    p.add_argument("--model", metavar="NAME",
                   help="the model the set must be of (scratch, finetune, hierarchical, option_critic, moe, latent, "
                        "mcp): a check, the set names its model; scratch goes with --from scratch:CHARACTER")
    p.add_argument("--mode", default="gating", choices=("gating", "gating+primitives"),
                   help="train the gating network over frozen primitives (default), or tune the primitives too "
                        "(a finetune set: gating+primitives only)")
    p.add_argument("--budget", type=parse_samples, default=1_000_000,
                   help="environment steps, e.g. 1M or 500k, rounded up to whole iterations (default 1M)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the training (default 0)")
    p.add_argument("--preset", default="fast_transfer", metavar="NAME|FILE.toml",
                   help="hyperparameters: a preset's name (fast_transfer, ours and the default; the paper's "
                        "MODEL_transfer_CHARACTER, e.g. mcp_transfer_humanoid) or a TOML file of PPOConfig fields "
                        "(its settings are recorded as overrides over fast_transfer; its policy, budget and seed "
                        "are not used: the set names the model, --budget and --seed the rest)")
    p.add_argument("--override", type=key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="a PPO setting over the preset, e.g. num_envs=8 or policy_lr=1e-4 (repeatable)")
    p.add_argument("--start", choices=("default", "reference"), default="default",
                   help="where training episodes start: standing in the default pose (default), or in reference "
                        "states of the set's pre-training corpus; evaluation always starts as the task defines")
    add_training_device(p)
    p.add_argument("--episodes", type=int, default=32, help="episodes of the evaluation (default 32, the README's)")
    p.add_argument("--eval-envs", type=int, default=16,
                   help="environments of the evaluation (default 16, the README's)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its checkpoint (exactly as an uninterrupted run; a larger "
                        "--budget extends it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: the training result and the evaluation {policy, random}")
    p.set_defaults(run=run_transfer)

    p = sub.add_parser(
        "compare", help="compare transfer runs over seeds: Table 2's table and Figure 9's curves",
        description="Compare finished transfer runs (RUN_DIR...: folders of `primo transfer` or "
                    "`bench/transfer_seeds.py`), or train a grid of them first (--tasks, --sets, --seeds, --budget, "
                    "--out: every task over every set of a character it is defined for, each mode and seed, into "
                    "OUT/TASK_CHARACTER/SET[_MODE]/seed_S; finished runs are kept, unfinished ones resumed from "
                    "their checkpoint). Runs are grouped by what they trained (task, character, the set's model and "
                    "weights, mode, start) into a Table-2-style table: rows task: character, a column per model, "
                    "cells the mean ± sample std over seeds (and their number) of the evaluated reward per step in "
                    "[0, 1], with each row's budget and random actions. Each run is evaluated as `primo transfer` "
                    "does (deterministic, --episodes episodes in --eval-envs environments, seed 1), from its "
                    "evaluation.json when it holds that evaluation (else evaluated and written there). The runs of "
                    "one row must share one budget, and a configuration may not repeat a seed. A grid also writes "
                    "OUT/table2.md, OUT/table2.csv, OUT/curves/TASK_CHARACTER.png and OUT/manifest.json (every run's "
                    "request, folder, `primo transfer` command and training time, the commit and the machine).")
    p.add_argument("runs", nargs="*", type=Path, metavar="RUN_DIR", help="finished transfer run folders")
    p.add_argument("--tasks", type=comma_list, metavar="T[,T...]",
                   help="a grid's transfer tasks, e.g. heading,dribble")
    p.add_argument("--sets", nargs="+", metavar="SET",
                   help="a grid's primitive sets: bundled names, set folders or `primo pretrain` run folders (the "
                        "model is each set's), and scratch:CHARACTER for Scratch on the task itself")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], metavar="S",
                   help="a grid's training seeds (default 0 1 2)")
    p.add_argument("--budget", type=parse_samples, help="a grid's environment steps per run, e.g. 1M")
    p.add_argument("--out", type=Path, help="a grid's folder, e.g. runs/cmp")
    p.add_argument("--modes", type=comma_list, default=["gating"], metavar="M[,M...]",
                   help="a grid's modes: gating (default), gating+primitives, or both (Figure 8)")
    p.add_argument("--start", choices=("default", "reference"), default="default",
                   help="a grid's training starts (as for primo transfer)")
    p.add_argument("--preset", default="fast_transfer", metavar="NAME|FILE.toml",
                   help="a grid's hyperparameters (as for primo transfer; default fast_transfer)")
    p.add_argument("--override", type=key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="a grid's PPO setting over the preset (repeatable)")
    p.add_argument("--models", type=comma_list, metavar="M[,M...]",
                   help="models to pre-train a set of for each of --characters at the grid's --budget (the paper's "
                        "preset MODEL_CHARACTER, or --pretrain-preset; seed 0; hierarchical: one primitive per clip "
                        "of --clips, --budget each) into OUT/sets/MODEL_CHARACTER, then added to the grid's sets "
                        "(--sets then optional); scratch adds scratch:CHARACTER; a model without a preset for a "
                        "character is skipped (Table 2's -), e.g. scratch,finetune,hierarchical,option_critic,moe,"
                        "latent,mcp")
    p.add_argument("--k", type=comma_list, metavar="K[,K...]",
                   help="the k ablation: MCP pre-trained once per k (OUT/sets/mcp_kK_CHARACTER) for each of "
                        "--characters, as --models mcp would (which --k implies), e.g. 4,8,16,32")
    p.add_argument("--characters", type=comma_list, metavar="C[,C...]",
                   help="with --models or --k: the characters to pre-train the sets for, e.g. humanoid,biped")
    p.add_argument("--clips", nargs="+", type=Path, default=[], metavar="DIR|FILE",
                   help="with --models or --k: the pre-training corpus (as for primo pretrain; the biped takes the "
                        "humanoid's, the ant none)")
    p.add_argument("--pretrain-preset", metavar="NAME",
                   help="with --models or --k: the pre-training preset (default MODEL_CHARACTER, the paper's)")
    p.add_argument("--pretrain-override", type=key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="with --models or --k: a PPO setting of the pre-training over its preset (repeatable)")
    p.add_argument("--via", metavar="URL",
                   help="train the grid's transfer runs as jobs of the primo service at URL (its workers or its Ray "
                        "cluster run them side by side; API key $PRIMO_API_KEY), then download, evaluate and tabulate "
                        "them here; a grid run again submits no run twice. Not with --models, --k or scratch:")
    p.add_argument("--no-progress", action="store_true", help="a grid's training without progress bars")
    p.add_argument("--episodes", type=int, default=32, help="episodes per evaluation (default 32, the README's)")
    p.add_argument("--eval-envs", type=int, default=16,
                   help="environments per evaluation (default 16, the README's)")
    p.add_argument("--plot", type=Path, metavar="OUT.png",
                   help="also write the learning curves into one PNG: a panel per row, mean over seeds with a ±1 "
                        "sample std band, x = environment steps")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(run=run_compare)


def eval_spec(args):
    """--episodes and --eval-envs as the evaluation's spec (seed 1, the README's)."""
    from imitation.learning.comparison import EvalSpec
    for flag, value in (("--episodes", args.episodes), ("--eval-envs", args.eval_envs)):
        if value < 1:
            raise ValueError(f"{flag}: must be at least 1, got {value}")
    return EvalSpec(episodes=args.episodes, num_envs=args.eval_envs)


def field_error(e) -> ValueError:
    """A FieldError as the CLI's error: the flag, then the message."""
    field = e.field.split(".")[0]
    flag = FLAGS.get(field, e.field)
    if field == "overrides" and "." in e.field:
        flag = f"--override {e.field.split('.', 1)[1]}"
    return ValueError(f"{flag}: {e.message}")


def preset_and_overrides(preset: str, overrides: dict) -> tuple[str, dict]:
    """``--preset`` and ``--override`` as train_transfer's preset name and overrides: a TOML file's
    settings become overrides over the default preset (the flags' over them)."""
    if not preset.endswith(".toml"):
        return preset, overrides
    from imitation.learning.config import PPOConfig, load_preset_file
    from imitation.learning.transfer_request import DEFAULT_PRESET, FIXED_FIELDS
    try:
        config = load_preset_file(preset)
    except ValueError as e:
        raise ValueError(f"--preset: {e}") from None
    settings = {f.name: getattr(config, f.name) for f in dataclasses.fields(PPOConfig) if f.name not in FIXED_FIELDS}
    return DEFAULT_PRESET, {**settings, **overrides}


def resolve_set(value: str) -> str:
    """A `primo pretrain` run folder stands for its primitive set (RUN/primitives)."""
    from imitation.learning.run_folder import RunFolder
    from imitation.learning.primitive_set import MANIFEST
    folder = RunFolder(value)
    if folder.path.is_dir() and not (folder.path / MANIFEST).is_file() and (folder.primitives / MANIFEST).is_file():
        return str(folder.primitives)
    return value


def check_model(model: str, scratch: str | None, primitive_set: str) -> None:
    """``--model``: a ValueError naming the flag when the set (or scratch:CHARACTER) is of another model."""
    from imitation.learning.config import POLICIES
    from imitation.learning.primitive_set import model_of, read_manifest
    if model not in POLICIES:
        raise ValueError(f"--model: unknown model {model!r}; known: {', '.join(POLICIES)}")
    if scratch is None:
        try:
            scratch = model_of(read_manifest(primitive_set))[0]
        except (ValueError, OSError) as e:
            raise ValueError(f"--primitive-set: {e}") from None
    if scratch != model:
        what = "--from scratch:CHARACTER trains Scratch" if scratch == "scratch" else \
            f"the set {primitive_set} is of model {scratch}"
        hint = "; Scratch is --from scratch:CHARACTER" if model == "scratch" else ""
        raise ValueError(f"--model {model}: {what}{hint}")


def run_transfer(args) -> int:
    from imitation.learning import comparison
    from imitation.learning.transfer import train_transfer
    from imitation.learning.transfer_request import FieldError

    spec = eval_spec(args)
    preset, overrides = preset_and_overrides(args.preset, dict(args.override))
    character = comparison.scratch_character(args.primitive_set)
    if args.model is not None:
        check_model(args.model, "scratch" if character is not None else None, resolve_set(args.primitive_set))
    if character is not None:
        result = train_scratch(args, character, preset, overrides)
    else:
        try:
            result = train_transfer(args.task, resolve_set(args.primitive_set), args.out, mode=args.mode,
                                    budget=args.budget, seed=args.seed, preset=preset, overrides=overrides,
                                    resume=args.resume, progress=not args.no_progress, backend=args.backend,
                                    device=args.device, start=args.start)
        except FieldError as e:
            raise field_error(e) from None
    if result["stopped"]:  # only an on_iteration callback stops a run; none here, but say so if it happens
        raise ValueError(f"{args.out}: training stopped before its budget; continue it with --resume")
    run = comparison.read_run(args.out)
    evaluation = comparison.evaluate_run(run, spec)
    if args.json:
        from imitation.learning.primitive_set import json_safe
        print(json.dumps(json_safe({"training": result, "evaluation": evaluation, "episodes": spec.episodes,
                                    "num_envs": spec.num_envs, "eval_seed": spec.seed})))
        return 0
    what = (f"{run.model}, trained on the task itself" if run.mode == comparison.FROM_SCRATCH else
            f"{run.model} set {run.set_label}, mode {run.mode}, start {run.start}")
    print(f"trained {result['samples']:,} environment steps of {run.task} ({run.character}, {what}, seed {run.seed}) "
          f"into {args.out}; artifact {result['artifact']}")
    print(f"evaluated over {spec.episodes} episodes ({spec.num_envs} environments, seed {spec.seed}), "
          "deterministic actions:")
    print_figures(evaluation)
    return 0


def train_scratch(args, character: str, preset: str, overrides: dict) -> dict:
    """``--from scratch:CHARACTER``: Scratch (E.2) trained on the task itself (``pretrain(...,
    task=TASK)``, preset scratch_CHARACTER unless --preset names a scratch preset)."""
    from imitation.envs import tasks
    from imitation.learning import comparison
    from imitation.learning.pretrain import pretrain
    from imitation.learning.transfer_request import DEFAULT_PRESET
    if args.task not in tasks.names(transfer=True):
        raise ValueError(f"--task: unknown transfer task {args.task!r}; known: {', '.join(tasks.names(transfer=True))}")
    if character not in tasks.get(args.task).characters:
        raise ValueError(f"--primitive-set: task {args.task!r} is for {', '.join(tasks.get(args.task).characters)}, "
                         f"not the {character}")
    for flag, value, default in (("--mode", args.mode, "gating"), ("--start", args.start, "default")):
        if value != default:
            raise ValueError(f"{flag}: Scratch trains its whole network on the task from the task's own starts; "
                             f"leave {flag} out")
    if args.preset != DEFAULT_PRESET and not args.preset.startswith("scratch") \
            and not args.preset.endswith(".toml"):
        raise ValueError(f"--preset {args.preset}: not a Scratch preset (scratch_CHARACTER, or a .toml file)")
    request = comparison.Request(args.task, args.primitive_set, args.seed, args.budget, preset=preset,
                                 overrides=overrides)
    try:
        config = comparison.scratch_config(request, character)
    except ValueError as e:
        raise ValueError(f"--preset/--override: {e}") from None
    result = pretrain(character, [], config, args.out, resume=args.resume, progress=not args.no_progress,
                      backend=args.backend, device=args.device, task=args.task)
    return {**result, "artifact": str(args.out / "checkpoint.safetensors")}


def print_figures(evaluation: dict) -> None:
    """The policy's and random actions' figures, one line each (reward per step in [0, 1])."""
    extra = [k for k in evaluation["policy"] if k not in ("reward_per_step", "episode_length", "fall_rate")]
    print(f"{'':<8}{'reward/step':>12}{'episode len':>12}{'fall rate':>10}" + (f"  {', '.join(extra)}" if extra else ""))
    for name in ("policy", "random"):
        r = evaluation[name]
        print(f"{name:<8}{r['reward_per_step']:>12.3f}{r['episode_length']:>12.1f}{r['fall_rate']:>10.2f}"
              + (f"  {', '.join(format_number(r.get(k)) for k in extra)}" if extra else ""))


def format_number(value) -> str:
    return "nan" if value is None else f"{value:.3f}"


GRID_FLAGS = ("tasks", "sets", "budget", "out")


def comma_list(text: str) -> list[str]:
    """heading,dribble -> ["heading", "dribble"]."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def run_compare(args) -> int:
    from imitation.learning import comparison

    spec = eval_spec(args)
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise ValueError(f"--plot {args.plot}: must be a .png file")
    grid_given = [f"--{f}" for f in GRID_FLAGS if getattr(args, f) is not None]
    pretraining = bool(args.k or args.models)
    if args.runs and (grid_given or pretraining):
        raise ValueError(f"give finished RUN_DIRs or a grid ({', '.join(grid_given or ['--models/--k'])}), not both")
    needed = [f for f in GRID_FLAGS if not (f == "sets" and pretraining)]   # pre-training brings its own sets
    if not args.runs and any(getattr(args, f) is None for f in needed):
        missing = [f"--{f}" for f in needed if getattr(args, f) is None]
        raise ValueError("give finished RUN_DIRs, or a grid to train: " + ", ".join(missing) + " missing")
    for flag, value in (("--characters", args.characters), ("--clips", args.clips),
                        ("--pretrain-preset", args.pretrain_preset), ("--pretrain-override", args.pretrain_override)):
        if value and not pretraining:
            raise ValueError(f"{flag}: for pre-training sets (--models, --k)")
    if args.via and (args.runs or pretraining):
        raise ValueError("--via: trains a grid's transfer runs (--tasks, --sets) on the service; " +
                         ("RUN_DIRs are finished already" if args.runs else "the service does not pre-train: "
                          "pre-train the sets without --via (or upload your own), then pass them as --sets"))
    if pretraining and not args.characters:
        raise ValueError(f"{'--models' if args.models else '--k'}: give --characters, the characters to pre-train "
                         "the sets for")
    say = (lambda run: None) if args.json else (
        lambda run: print(f"evaluating {run.path} ...", file=sys.stderr, flush=True))
    trained = []
    if args.runs:
        folders = args.runs
    else:
        trained = train_grid(args)
        folders = [t["folder"] for t in trained]
    cells = comparison.compare(folders, spec, progress=say)
    plot = str(comparison.plot_curves(cells, args.plot)) if args.plot is not None else None
    if trained:
        write_grid_outputs(args, cells, spec, trained)
    if args.json:
        from imitation.learning.primitive_set import json_safe
        print(json.dumps(json_safe({"episodes": spec.episodes, "num_envs": spec.num_envs, "eval_seed": spec.seed,
                                    "plot": plot, "cells": [cell_json(c) for c in cells]})))
        return 0
    print(comparison.table(cells, spec))
    if plot:
        print(f"learning curves: {plot}")
    if trained:
        print(f"written: {args.out / 'table2.md'}, {args.out / 'table2.csv'}, {args.out / 'curves'}/, "
              f"{args.out / 'manifest.json'}")
    return 0


def train_grid(args) -> list[dict]:
    """Train (or resume, or keep) every run of the grid; each run's request, folder and minutes."""
    from imitation.learning import comparison
    from imitation.learning.transfer_request import MODES, FieldError

    for mode in args.modes:
        if mode not in MODES:
            raise ValueError(f"--modes: {mode!r} is not one of {', '.join(MODES)}")
    if len(set(args.seeds)) < len(args.seeds):
        raise ValueError(f"--seeds: a seed given twice ({' '.join(map(str, args.seeds))})")
    preset, overrides = preset_and_overrides(args.preset, dict(args.override))
    sets = [resolve_set(s) for s in args.sets or []]
    if args.k or args.models:
        sets += pretrain_sets(args)
    try:
        runs = comparison.grid(args.tasks, sets, args.seeds, args.budget, args.out, modes=tuple(args.modes),
                               start=args.start, preset=preset, overrides=overrides)
    except ValueError as e:
        raise ValueError(f"--tasks/--sets: {e}") from None
    if args.via:
        from service.client import Client
        from service.grid_jobs import train_via
        say = (lambda text: None) if args.json else (lambda text: print(text, file=sys.stderr, flush=True))
        with Client(args.via) as client:
            minutes = train_via(client, runs, say)
        return [{"folder": folder, "request": dataclasses.asdict(request), "minutes": m}
                for (request, folder), m in zip(runs, minutes)]
    done = []
    for i, (request, folder) in enumerate(runs, 1):
        if not args.json:
            print(f"[{i}/{len(runs)}] {folder}", file=sys.stderr, flush=True)
        try:
            run, minutes = comparison.ensure_run(request, folder, progress=not (args.no_progress or args.json))
        except FieldError as e:
            raise field_error(e) from None
        done.append({"folder": folder, "request": dataclasses.asdict(request), "minutes": minutes})
    return done


def pretrain_sets(args) -> list[str]:
    """The sets of --models and --k (``comparison.pretrained_sets``), pre-trained or kept, and
    scratch:CHARACTER for scratch; what was pre-trained is kept on ``args`` for the grid's
    manifest (each set's character, model, k, folder, config and minutes)."""
    from imitation.learning import comparison
    from imitation.learning.run_folder import RunFolder
    from primo.commands.train_commands import clip_files
    ks = None
    if args.k:
        try:
            ks = [int(k) for k in args.k]
        except ValueError:
            raise ValueError(f"--k: whole numbers, e.g. 4,8,16,32; got {','.join(args.k)}") from None
        if len(set(ks)) < len(ks) or min(ks) < 1:
            raise ValueError(f"--k: each k once, at least 1; got {','.join(args.k)}")
    models = list(dict.fromkeys(args.models or ["mcp"]))
    if ks and "mcp" not in models:
        raise ValueError("--k: the k ablation is MCP's; add mcp to --models")
    trained = [m for m in models if m != "scratch"]
    if not args.json:
        ablation = f" (mcp with k = {', '.join(map(str, ks))})" if ks else ""
        print(f"pre-training sets of {', '.join(trained)}{ablation} for {', '.join(args.characters)}",
              file=sys.stderr, flush=True)
    try:
        sets, skipped = comparison.pretrained_sets(
            args.characters, trained, args.budget, args.out, clip_files(args.clips) if args.clips else [], ks=ks,
            preset=args.pretrain_preset, overrides=dict(args.pretrain_override),
            progress=not (args.no_progress or args.json))
    except ValueError as e:
        raise ValueError(f"--models: {e}" if str(e).startswith("unknown model") else str(e)) from None
    if skipped and not args.json:
        print(f"no preset, skipped (Table 2's -): {', '.join(skipped)}", file=sys.stderr, flush=True)
    args.pretrained = [{"character": s.character, "model": s.model, "k": s.k, "folder": str(s.folder),
                        "config": s.config, "training_minutes": s.minutes} for s in sets]
    scratch = [f"scratch:{c}" for c in args.characters] if "scratch" in models else []
    return scratch + [str(RunFolder(s.folder).primitives) for s in sets]


def transfer_command(trained: dict) -> str:
    """The `primo transfer` command that trains one run of a grid (as the grid did)."""
    import shlex
    r = trained["request"]
    words = ["primo", "transfer", "--task", r["task"], "--from", r["primitive_set"], "--out", str(trained["folder"]),
             "--mode", r["mode"], "--budget", str(r["budget"]), "--seed", str(r["seed"]), "--start", r["start"],
             "--preset", r["preset"]]
    for key, value in r["overrides"].items():
        words += ["--override", f"{key}={json.dumps(value)}"]
    return shlex.join(words)


def write_grid_outputs(args, cells, spec, trained) -> None:
    """OUT/table2.md, table2.csv, curves/TASK_CHARACTER.png and manifest.json (atomic writes)."""
    from imitation.learning import comparison
    from imitation.learning.primitive_set import json_safe, software_versions
    from primo.files import atomic_write_text

    out = args.out
    atomic_write_text(out / "table2.md", comparison.table(cells, spec) + "\n")
    atomic_write_text(out / "table2.csv", comparison.table_csv(cells))
    for row in dict.fromkeys(c.first.row for c in cells):
        comparison.plot_curves([c for c in cells if c.first.row == row], out / "curves" / f"{row[0]}_{row[1]}.png")
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                cwd=Path(__file__).resolve().parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    arguments = {k: (v if isinstance(v, (int, float, bool, type(None))) else
                     [str(x) for x in v] if isinstance(v, list) else str(v)) for k, v in vars(args).items() if k != "run"}
    manifest = {"arguments": arguments, "commit": commit, "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                                              "processor": platform.processor(), **software_versions()},
                "evaluation": dataclasses.asdict(spec),
                "runs": [{**t["request"], "folder": str(t["folder"]), "command": transfer_command(t),
                          "training_minutes": t["minutes"],
                          "iteration_minutes": comparison.iteration_minutes(t["folder"])} for t in trained],
                "pretrained": getattr(args, "pretrained", [])}
    atomic_write_text(out / "manifest.json", json.dumps(json_safe(manifest), indent=2) + "\n")


def cell_json(cell) -> dict:
    """A cell as JSON: what it trained, its runs, the summary over seeds (a std of one seed: null)."""
    from imitation.learning.primitive_set import json_safe
    run = cell.first
    return {"task": run.task, "character": run.character, "model": run.model, "k": run.k,
            "primitive_set": run.set_label, "primitive_set_sha256": run.set_sha256, "mode": run.mode,
            "start": run.start, "budget": run.budget, "label": cell.label, "seeds": cell.seeds,
            "runs": [str(r.path) for r in cell.runs], "summary": json_safe(cell.summary()),
            "learning_speed": json_safe({str(f): v for f, v in cell.learning_speed.items()}),
            "per_seed": {str(r.seed): e["policy"] for r, e in zip(cell.runs, cell.evaluations)},
            "random": cell.evaluations[0]["random"]}
