"""Transfer runs compared over seeds: the one home of the seed-sweep logic (``primo transfer``,
``primo compare`` and ``bench/transfer_seeds.py`` use it).

A finished transfer run is a run folder with a gating artifact (``gating/manifest.json``) and
``metrics.csv`` (``run_folder.RunFolder``); a run from scratch (Scratch on the task itself,
``pretrain(..., task=TASK)``) is one whose checkpoint reached its budget. ``read_run`` reads what it trained (task, character,
the set's model and identity, mode, start, budget, seed); ``evaluate_run`` evaluates it as the
README does (``EvalSpec``: ``evaluate_gating`` over 32 episodes in 16 environments with seed 1,
deterministic, next to uniform random actions), cached in the run folder's ``evaluation.json``
(an entry per spec, for the weights of one SHA-256); ``compare`` groups runs by what they trained
(the cell of a Table-2-style table: rows task: character, columns the model, its set, the mode
and the start), checks each row trained one budget and no seed twice, and gives each cell's mean
and sample standard deviation (ddof=1) over seeds of the evaluated reward per step in [0, 1];
``plot_curves`` draws the cells' learning curves (mean over seeds with a +-1 sample std band,
x = environment steps), as the paper's Figure 9. ``pretrained_sets`` pre-trains the sets a grid
then transfers: each model's per character, and the MCP sets of the k ablation (k = 4, 8, 16, 32).

Imports neither torch nor MuJoCo itself (the functions that need them import them).
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from primo.files import atomic_write_bytes, atomic_write_text

from .run_folder import GATING_MANIFEST, GATING_WEIGHTS, RunFolder
from .runlog import read_metrics

EVALUATION_FORMAT = 2
#: The mode of a run trained on the task itself, without a primitive set (Scratch), and the
#: "set" that asks a sweep for one: ``scratch:CHARACTER``.
FROM_SCRATCH = "from scratch"
SCRATCH = "scratch:"


@dataclass(frozen=True)
class EvalSpec:
    """How a transfer run is evaluated: ``episodes`` whole episodes over ``num_envs``
    environments, starts and random actions drawn from ``seed`` (the README's figures: 32, 16, 1)."""

    episodes: int = 32
    num_envs: int = 16
    seed: int = 1

    def __post_init__(self):
        for name in ("episodes", "num_envs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")


@dataclass(frozen=True)
class Run:
    """A finished run of a transfer task: its folder and what it trained (from its gating
    manifest; a run from scratch's from its checkpoint, with ``mode`` FROM_SCRATCH and no set)."""

    path: Path
    task: str
    character: str
    model: str
    k: int | None
    set_label: str
    set_sha256: str
    mode: str
    start: str
    budget: int
    seed: int
    samples: int

    @property
    def row(self) -> tuple[str, str]:
        """The Table-2 row: (task, character)."""
        return self.task, self.character

    @property
    def cell(self) -> tuple:
        """What the run trained but for its seed: its runs over seeds are one cell."""
        return self.task, self.character, self.model, self.set_sha256, self.mode, self.start


def read_run(path: str | Path) -> Run:
    """The finished run of a transfer task in ``path`` (a transfer run, or a run from scratch);
    a ValueError naming the folder when it is missing, holds no such run, or is not finished."""
    folder = RunFolder(path)
    manifest_path = folder.gating / GATING_MANIFEST
    if not folder.path.is_dir():
        raise ValueError(f"{folder.path}: no such run folder")
    if not manifest_path.is_file():
        if folder.checkpoint.is_file():
            return read_scratch_run(folder)
        raise ValueError(f"{folder.path}: not a finished transfer run (no {folder.gating.name}/{GATING_MANIFEST})")
    try:
        m = json.loads(manifest_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{manifest_path}: not JSON ({e})") from None
    if not isinstance(m, dict) or m.get("format") != "primo.gating":
        raise ValueError(f"{manifest_path}: not a primo gating manifest")
    try:
        pset = m["primitive_set"]
        return Run(path=folder.path, task=m["task"], character=m["character"], model=m.get("policy") or "mcp",
                   k=m.get("k"), set_label=set_label(Path(pset["path"]), pset["name"]), set_sha256=pset["sha256"],
                   mode=m["mode"], start=m.get("start", "default"),  # runs before start= had the default start
                   budget=int(m["budget"]), seed=int(m["seed"]), samples=int(m["samples"]))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{manifest_path}: missing or bad field {e}") from None


def read_scratch_run(folder: RunFolder) -> Run:
    """A run trained on a transfer task itself, without a primitive set (Scratch, E.2:
    ``pretrain(character, [], config, out, task=TASK)``), from its checkpoint; a ValueError when
    the checkpoint is an unfinished transfer run's, or a pre-training run's on another task, or
    short of its budget."""
    from imitation.envs import tasks
    from .checkpoints import read_checkpoint_meta
    meta = read_checkpoint_meta(folder.checkpoint)
    config = meta.get("config") or {}
    if "mode" in meta:
        raise ValueError(f"{folder.path}: an unfinished transfer run (no {folder.gating.name}/{GATING_MANIFEST}; "
                         f"{meta.get('samples', 0):,} of {config.get('budget', 0):,} steps): finish it with "
                         "`primo transfer ... --resume`")
    if meta.get("task") not in tasks.names(transfer=True):
        raise ValueError(f"{folder.path}: a pre-training run (task {meta.get('task') or 'imitation'}), not a "
                         "transfer run")
    if meta["samples"] < config["budget"]:
        raise ValueError(f"{folder.path}: an unfinished run of {meta['task']} from scratch ({meta['samples']:,} of "
                         f"{config['budget']:,} steps): finish it with --resume")
    return Run(path=folder.path, task=meta["task"], character=meta["character"], model=config.get("policy", "mcp"),
               k=(config.get("policy_options") or {}).get("k"), set_label="", set_sha256="", mode=FROM_SCRATCH,
               start="default", budget=int(config["budget"]), seed=int(config["seed"]), samples=int(meta["samples"]))


def set_label(path: Path, name: str) -> str:
    """A primitive set's name for a table: its folder's name, or for the ``primitives/`` folder
    of a ``primo pretrain`` run, that run's."""
    return path.parent.name if name == "primitives" and path.parent.name else name


@dataclass(frozen=True)
class Request:
    """One transfer run of a sweep: ``train_transfer``'s arguments but the folder."""

    task: str
    primitive_set: str
    seed: int
    budget: int
    mode: str = "gating"
    start: str = "default"
    preset: str = "fast_transfer"
    overrides: dict = dataclasses.field(default_factory=dict)

    def describe(self) -> str:
        return (f"{self.task}, seed {self.seed}, budget {self.budget:,}, mode {self.mode}, start {self.start}")


def check_request(run: Run, request: Request) -> None:
    """A ValueError when the finished run in the folder a request names trained something else
    (another task, seed, budget, mode, start or primitive set)."""
    from .primitive_set import resolve
    from .transfer import weights_sha256
    scratch = scratch_character(request.primitive_set)
    trained = (run.task, run.seed, run.budget, run.mode, run.start)
    wanted = (request.task, request.seed, request.budget, FROM_SCRATCH if scratch else request.mode, request.start)
    if trained != wanted:
        raise ValueError(f"{run.path}: holds a finished run of {run.task}, seed {run.seed}, budget {run.budget:,}, "
                         f"mode {run.mode}, start {run.start}, not of {request.describe()} (another --out, or "
                         "`primo transfer --resume` with a larger --budget to extend it)")
    if scratch:
        if (run.model, run.character) != ("scratch", scratch):
            raise ValueError(f"{run.path}: a {run.model} run of the {run.character}, not Scratch's of the {scratch}")
    elif weights_sha256(resolve(request.primitive_set)) != run.set_sha256:
        raise ValueError(f"{run.path}: trained over another primitive set than {request.primitive_set}")


def scratch_character(primitive_set: str) -> str | None:
    """The character of a ``scratch:CHARACTER`` request (Scratch trains on the task itself), else None."""
    text = str(primitive_set)
    return text[len(SCRATCH):] if text.startswith(SCRATCH) else None


def scratch_config(request: Request, character: str):
    """Scratch's PPO config for a request: the paper's preset ``scratch_CHARACTER`` (Table 6; or
    the request's preset where it names a scratch preset), then the overrides, budget and seed."""
    from .config import load_preset, preset_names
    name = request.preset if request.preset.startswith("scratch") else f"scratch_{character}"
    if name not in preset_names():
        raise ValueError(f"{SCRATCH}{character}: no preset {name!r} for Scratch on the {character}")
    config = load_preset(name)
    fields = {f.name for f in dataclasses.fields(config)}
    for key in request.overrides:
        if key not in fields or key in ("policy", "policy_options", "budget", "seed"):
            raise ValueError(f"overrides.{key}: unknown or fixed setting")
    return dataclasses.replace(config, **request.overrides, budget=request.budget, seed=request.seed).validate()


def ensure_run(request: Request, out: str | Path, progress: bool = False) -> tuple[Run, float | None]:
    """The finished run of ``request`` in ``out``: the one there (checked to be of this request),
    else trained (continued from its checkpoint where ``out`` holds one: exact resume). Returns
    the run and the minutes its training took (None when it was there)."""
    import time
    from .transfer import train_transfer
    folder = RunFolder(out)
    run = finished_run(folder)
    if run is not None:
        check_request(run, request)
        return run, None
    began = time.perf_counter()
    character = scratch_character(request.primitive_set)
    if character is not None:
        from .pretrain import pretrain
        result = pretrain(character, [], scratch_config(request, character), out, task=request.task,
                          resume=folder.checkpoint.is_file(), progress=progress)
        if result["stopped"]:
            raise ValueError(f"{out}: training stopped before its budget")
        return read_run(out), (time.perf_counter() - began) / 60
    result = train_transfer(request.task, request.primitive_set, out, mode=request.mode, budget=request.budget,
                            seed=request.seed, preset=request.preset, overrides=dict(request.overrides),
                            start=request.start, resume=folder.checkpoint.is_file(), progress=progress)
    if result["stopped"]:
        raise ValueError(f"{out}: training stopped before its budget")
    return read_run(out), (time.perf_counter() - began) / 60


def finished_run(folder: RunFolder) -> Run | None:
    """The finished run in the folder (a transfer run's artifact, or a run from scratch at its
    budget), None when there is none yet."""
    from .checkpoints import read_checkpoint_meta
    if (folder.gating / GATING_MANIFEST).is_file():
        return read_run(folder.path)
    if folder.checkpoint.is_file():
        meta = read_checkpoint_meta(folder.checkpoint)
        if "mode" not in meta and meta.get("samples", 0) >= (meta.get("config") or {}).get("budget", math.inf):
            return read_run(folder.path)
    return None


def grid(tasks: list[str], sets: list[str], seeds: list[int], budget: int, out: str | Path, *,
         modes: tuple[str, ...] = ("gating",), start: str = "default", preset: str = "fast_transfer",
         overrides: dict | None = None) -> list[tuple[Request, Path]]:
    """The runs of a comparison: every task over every set of a character the task is defined
    for (the others are Table 2's "-"), every mode and seed, each in its folder
    ``out/TASK_CHARACTER/SET[_MODE]/seed_S``; Scratch and a set trained whole in transfer
    (``WHOLE_MODELS``: Finetune) have one mode, once (``SET/seed_S``). A task or set that is
    unknown, or a grid with no run, is a ValueError naming it."""
    from imitation.envs import tasks as registry
    from .primitive_set import WHOLE_MODELS, model_of, read_manifest, resolve
    known = registry.names(transfer=True)
    characters, only_mode = {}, {}
    for s in sets:
        scratch = scratch_character(s)
        if scratch is not None:
            if scratch not in registry.characters():
                raise ValueError(f"{s}: unknown character {scratch!r}; known: {', '.join(registry.characters())}")
            characters[s], only_mode[s] = (scratch, "scratch"), "gating"   # Scratch's request mode: unused
            continue
        folder = resolve(s)
        manifest = read_manifest(folder)
        characters[s] = (manifest["character"], set_label(folder, folder.name))
        if model_of(manifest)[0] in WHOLE_MODELS:
            only_mode[s] = "gating+primitives"
    labels = [label for _, label in characters.values()]
    if len(set(zip(labels, [c for c, _ in characters.values()]))) < len(labels):
        raise ValueError(f"sets with one name ({', '.join(labels)}): each set needs its own folder name")
    out, runs = Path(out), []
    for task in tasks:
        if task not in known:
            raise ValueError(f"unknown transfer task {task!r}; known: {', '.join(known)}")
        for s in sets:
            character, label = characters[s]
            if character not in registry.get(task).characters:
                continue
            for mode in ((only_mode[s],) if s in only_mode else modes):   # trained whole: once
                name = label if mode == "gating" or s in only_mode else f"{label}_{mode.replace('+', '_')}"
                for seed in seeds:
                    request = Request(task, s, seed, budget, mode, start, preset, dict(overrides or {}))
                    runs.append((request, out / f"{task}_{character}" / name / f"seed_{seed}"))
    if not runs:
        raise ValueError(f"no run: no set is of a character the tasks ({', '.join(tasks)}) are defined for")
    return runs


@dataclass(frozen=True)
class PretrainedSet:
    """One set a grid pre-trains: its character, model, k (MCP's in the k ablation; else the
    preset's), run folder (the set is its primitives/) and the minutes its pre-training took
    (None when it was there)."""

    character: str
    model: str
    k: int | None
    folder: Path
    minutes: float | None
    config: dict


def pretrained_sets(characters: list[str], models: list[str], budget: int, out: str | Path, clips: list, *,
                    ks: list[int] | None = None, preset: str | None = None, overrides: dict | None = None,
                    seed: int = 0, progress: bool = False) -> tuple[list[PretrainedSet], list[str]]:
    """The sets a grid transfers, pre-trained for ``budget`` samples each (the hierarchical
    model: each primitive) on the character's pre-training task (imitation of ``clips``: the biped
    takes the humanoid's; the Ant's direction task takes none): for each character and model of
    ``primitive_set.MODELS`` in ``models``, the paper's preset ``MODEL_CHARACTER`` (or ``preset``),
    then ``overrides``, budget and seed, into ``out/sets/MODEL_CHARACTER``; with ``ks``, MCP once
    per k (the k ablation: ``out/sets/mcp_kK_CHARACTER``); the hierarchical model one primitive
    per clip (``hierarchical``). A model without a preset for a character (Table 8 has no T-Rex)
    is skipped, as Table 2's "-". A finished set is kept after checking it is of this request
    (character, model, k, budget); an unfinished run continues from its checkpoint. Returns the
    sets and the skipped (model, character) pairs as "MODEL_CHARACTER"."""
    import time

    from imitation.envs import tasks as registry

    from .config import load_preset, preset_names
    from .hierarchical import pretrain_hierarchical, primitive_clips
    from .pretrain import pretrain
    from .primitive_set import MANIFEST, MODELS, model_of, read_manifest
    for model in models:
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r} to pre-train; known: {', '.join(MODELS)} (and scratch, "
                             "which trains on the task itself)")
    for k in ks or []:
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be a whole number >= 1, got {k!r}")
    done, skipped = [], []
    for character in characters:
        if character not in registry.characters():
            raise ValueError(f"unknown character {character!r}; known: {', '.join(registry.characters())}")
        takes_clips = registry.get(registry.pretraining_task(character)).clips
        if takes_clips and not clips:
            raise ValueError(f"the {character} pre-trains by imitation: give its clips (--clips)")
        for model in models:
            name = preset or f"{model}_{character}"
            if name not in preset_names():
                if preset is not None or model == "mcp":
                    raise ValueError(f"no preset {name!r} for {model} on the {character} (--pretrain-preset)")
                skipped.append(f"{model}_{character}")
                continue
            base = load_preset(name)
            if base.policy != model:
                raise ValueError(f"preset {name!r} trains {base.policy}, not {model}")
            fields = {f.name for f in dataclasses.fields(base)}
            for key in overrides or {}:
                if key not in fields or key in ("policy", "policy_options", "budget", "seed"):
                    raise ValueError(f"--pretrain-override {key}: unknown or fixed setting")
            for k in (ks if model == "mcp" and ks else [None]):
                options = base.policy_options if k is None else {**base.policy_options, "k": k}
                config = dataclasses.replace(base, **(overrides or {}), policy_options=options, budget=budget,
                                             seed=seed).validate()
                folder = RunFolder(Path(out) / "sets" / (f"mcp_k{k}_{character}" if k else f"{model}_{character}"))
                minutes = None
                if (folder.primitives / MANIFEST).is_file():
                    m = read_manifest(folder.primitives)
                    got = (m["character"], model_of(m)[0], m["k"] if k else None, m["budget"])
                    if got != (character, model, k, budget):
                        raise ValueError(f"{folder.path}: holds a set of the {got[0]} ({got[1]}, k {m['k']}, budget "
                                         f"{got[3]:,}), not of the {character} ({model}"
                                         f"{f', k {k}' if k else ''}, budget {budget:,})")
                else:
                    began = time.perf_counter()
                    corpus = list(clips) if takes_clips else []
                    if model == "hierarchical":
                        result = pretrain_hierarchical(character, primitive_clips(corpus, None), config, folder.path,
                                                       resume=True, progress=progress)
                    else:
                        result = pretrain(character, corpus, config, folder.path, resume=folder.checkpoint.is_file(),
                                          progress=progress)
                    if result["stopped"]:
                        raise ValueError(f"{folder.path}: pre-training stopped before its budget")
                    minutes = (time.perf_counter() - began) / 60
                k_of = read_manifest(folder.primitives)["k"]
                done.append(PretrainedSet(character, model, k_of, folder.path, minutes, dataclasses.asdict(config)))
    return done, skipped

def figures(report: dict) -> dict:
    """The README's columns from one ``evaluate_gating`` report: reward per step (in [0, 1]),
    episode length (control steps), fall rate, then the task's diagnostics (per step means)."""
    return {"reward_per_step": report["mean_reward_per_step"],
            "episode_length": report["mean_episode_length"],
            "fall_rate": report["fall_rate"], **report["diagnostics"]}


def evaluate_run(run: Run, spec: EvalSpec = EvalSpec(), on_evaluate=None) -> dict:
    """``{"policy": figures, "random": figures}`` of the run evaluated as ``spec`` says (see
    ``figures``), from the run folder's ``evaluation.json`` when it holds this spec's evaluation of
    these weights (the gating artifact's; a run from scratch's checkpoint), else evaluated
    (``transfer.evaluate_gating``; ``on_evaluate(run)`` called first) and added there (one entry
    per spec; other weights' entries dropped)."""
    folder = RunFolder(run.path)
    weights = folder.checkpoint if run.mode == FROM_SCRATCH else folder.gating / GATING_WEIGHTS
    sha = hashlib.sha256(weights.read_bytes()).hexdigest()
    wanted = dataclasses.asdict(spec)
    entries = []
    try:
        saved = json.loads(folder.evaluation.read_text())
        if saved.get("format_version") == EVALUATION_FORMAT and saved.get("weights_sha256") == sha:
            entries = [e for e in saved["evaluations"] if isinstance(e, dict)]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        pass  # none yet, or unreadable: evaluate
    for entry in entries:
        if {k: entry.get(k) for k in wanted} == wanted and "policy" in entry and "random" in entry:
            return {"policy": entry["policy"], "random": entry["random"]}
    if on_evaluate is not None:
        on_evaluate(run)
    from .primitive_set import json_safe
    from .transfer import evaluate_gating
    if run.mode == FROM_SCRATCH:
        report = evaluate_scratch(run, spec)
    else:
        report = evaluate_gating(folder.gating, episodes=spec.episodes, num_envs=spec.num_envs, seed=spec.seed,
                                 random_baseline=True)
    result = json_safe({"policy": figures(report), "random": figures(report["random"])})  # NaN as None
    entries = [e for e in entries if {k: e.get(k) for k in wanted} != wanted] + [{**wanted, **result}]
    atomic_write_text(folder.evaluation, json.dumps({"format_version": EVALUATION_FORMAT, "weights_sha256": sha,
                                                     "evaluations": entries}, indent=2) + "\n")
    return result


def evaluate_scratch(run: Run, spec: EvalSpec) -> dict:
    """``evaluate_gating``'s report (with ``random``) for a run trained on the task itself: its
    last checkpoint's policy (``evaluate.load_run``) on the same episodes."""
    from imitation.envs import tasks
    from .evaluate import evaluate, load_run, random_actor
    from .transfer import per_step_in_unit_range
    act, _ = load_run(run.path)
    report = per_step_in_unit_range(evaluate(tasks.make(run.task, run.character, spec.num_envs, spec.seed), act,
                                             spec.episodes))
    env = tasks.make(run.task, run.character, spec.num_envs, spec.seed)
    report["random"] = per_step_in_unit_range(evaluate(env, random_actor(env.action_size, spec.seed), spec.episodes))
    return report


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; NaN for one value)."""
    values = np.asarray(values, dtype=float)
    return float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else math.nan


@dataclass
class Cell:
    """A cell of the table: the runs of one configuration over seeds (sorted by seed), their
    evaluations, the figures' mean and sample std over seeds."""

    runs: list[Run]
    evaluations: list[dict]
    label: str = ""

    @property
    def first(self) -> Run:
        return self.runs[0]

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.runs]

    def summary(self) -> dict:
        """Each figure's {"mean", "std"} over seeds (the figures every seed has)."""
        names = [k for k in self.evaluations[0]["policy"] if all(k in e["policy"] for e in self.evaluations)]
        out = {}
        for k in names:
            mean, std = mean_std([e["policy"][k] if e["policy"][k] is not None else math.nan for e in self.evaluations])
            out[k] = {"mean": mean, "std": std}
        return out

    @functools.cached_property
    def learning_speed(self) -> dict[float, dict]:
        """Figure 9's curves read at ``SPEED_AT`` of the budget: for each fraction, the
        {"mean", "std"} over seeds of ``training_rewards_at`` (NaN where a seed has no iteration
        yet). Read once per cell: the table, the CSV and the JSON all show it."""
        per_seed = np.array([training_rewards_at(r, SPEED_AT) for r in self.runs])   # (seeds, fractions)
        out = {}
        for i, fraction in enumerate(SPEED_AT):
            mean, std = mean_std(per_seed[:, i])
            out[fraction] = {"mean": mean, "std": std}
        return out


#: Where the learning-speed table reads the training curves: fractions of the row's budget.
SPEED_AT = (0.25, 0.5, 1.0)


def training_rewards_at(run: Run, fractions) -> list[float]:
    """The run's training reward per step in [0, 1] (``curve``: stochastic actions, as trained)
    at each of ``fractions`` of its budget: the mean over its iterations in the tenth of the
    budget that ends there (the last iteration before it where none falls inside: batches differ
    by model), NaN before its first iteration. A mean over a stretch of steps, not one
    iteration's batch, so that runs whose iterations are of different sizes read alike."""
    steps, reward = curve(run)
    out = []
    for fraction in fractions:
        end = fraction * run.budget
        inside = np.nonzero((steps <= end) & (steps > end - 0.1 * run.budget))[0]
        if not len(inside):
            inside = np.nonzero(steps <= end)[0][-1:]
        out.append(float(reward[inside].mean()) if len(inside) else math.nan)
    return out


#: Table 2's columns in the paper's order (section E's model names, ``config.POLICIES``); other
#: models follow.
MODEL_ORDER = ("scratch", "finetune", "hierarchical", "option_critic", "moe", "latent", "mcp")
#: The paper's Table 2 (supplement, section B): (task, character) -> model -> (mean, std) of the
#: final policies' normalised return; None where the paper marks the row "-".
PAPER_TABLE2 = {
    ("heading", "biped"): (0.927, 0.032, 0.970, 0.002, 0.834, 0.001, 0.952, 0.012, 0.918, 0.002, 0.970, 0.001,
                           0.976, 0.002),
    ("heading", "humanoid"): (0.965, 0.010, 0.975, 0.008, 0.681, 0.006, 0.958, 0.001, 0.857, 0.018, 0.969, 0.002,
                              0.970, 0.003),
    ("heading", "trex"): (0.840, 0.003, 0.953, 0.004, None, None, 0.830, 0.004, 0.672, 0.011, 0.686, 0.003,
                          0.932, 0.007),
    ("carry", "biped"): (0.027, 0.035, 0.324, 0.014, 0.001, 0.002, 0.346, 0.011, 0.013, 0.013, 0.456, 0.031,
                         0.575, 0.032),
    ("dribble", "biped"): (0.072, 0.012, 0.651, 0.025, 0.546, 0.024, 0.046, 0.008, 0.073, 0.021, 0.768, 0.012,
                           0.782, 0.008),
    ("dribble", "humanoid"): (0.076, 0.024, 0.598, 0.030, 0.198, 0.002, 0.058, 0.007, 0.043, 0.021, 0.751, 0.006,
                              0.805, 0.006),
    ("dribble", "trex"): (0.065, 0.032, 0.074, 0.011, None, None, 0.098, 0.013, 0.070, 0.017, 0.115, 0.013,
                          0.781, 0.021),
    ("holdout", "ant"): (0.951, 0.093, 0.885, 0.062, None, None, None, None, None, None, 0.745, 0.060,
                         0.812, 0.030),
}


def paper_figure(row: tuple[str, str], model: str) -> tuple[float, float] | None:
    """The paper's Table 2 cell (mean, std) for a row and model, None where it has none."""
    values = PAPER_TABLE2.get(row)
    if values is None or model not in MODEL_ORDER:
        return None
    i = MODEL_ORDER.index(model)
    mean, std = values[2 * i], values[2 * i + 1]
    return None if mean is None else (mean, std)


def column_order(run: Run) -> tuple:
    """Where a run's column sits: the paper's model order, then its label."""
    rank = MODEL_ORDER.index(run.model) if run.model in MODEL_ORDER else len(MODEL_ORDER)
    return rank, run.model, column_label(run, False)


def column_label(run: Run, ambiguous: bool) -> str:
    """The column a run's cell sits in: model (k), set, and mode and start where not the default."""
    if run.mode == FROM_SCRATCH:
        return run.model if run.model == "scratch" else f"{run.model} from scratch"
    label = f"{run.model}" + (f" k={run.k}" if run.k else "") + f" ({run.set_label}"
    label += f" {run.set_sha256[:8]})" if ambiguous else ")"
    if run.mode != "gating":
        label += f" {run.mode}"
    if run.start != "default":
        label += f" start={run.start}"
    return label


def compare(paths: list[str | Path], spec: EvalSpec = EvalSpec(), progress=None) -> list[Cell]:
    """The cells of the runs in ``paths`` (each a finished transfer run), ordered by row then
    column, each evaluated as ``spec`` says. ValueErrors: a folder that is no finished run, one
    folder given twice, two runs of one cell with the same seed, a row whose runs trained for
    different budgets (each named). ``progress(run)`` is called before a run is evaluated (not
    when its evaluation is cached)."""
    runs, seen = [], {}
    for p in paths:
        run = read_run(p)
        where = run.path.resolve()
        if where in seen:
            raise ValueError(f"{p}: given twice (also as {seen[where]})")
        seen[where] = p
        runs.append(run)
    if not runs:
        raise ValueError("no runs to compare")
    budgets: dict[tuple, dict[int, Run]] = {}
    for run in runs:
        budgets.setdefault(run.row, {}).setdefault(run.budget, run)
    for row, by_budget in budgets.items():
        if len(by_budget) > 1:
            named = ", ".join(f"{r.path} ({b:,} steps)" for b, r in sorted(by_budget.items()))
            raise ValueError(f"{row[0]}: {row[1]}: runs of different budgets in one row ({named}): compare runs "
                             "trained for one budget")
    cells: dict[tuple, list[Run]] = {}
    for run in runs:
        cells.setdefault(run.cell, []).append(run)
    for group in cells.values():
        by_seed: dict[int, Run] = {}
        for run in group:
            if run.seed in by_seed:
                raise ValueError(f"{run.path} and {by_seed[run.seed].path}: two runs of one configuration with "
                                 f"seed {run.seed}")
            by_seed[run.seed] = run
        group.sort(key=lambda r: r.seed)
    labels: dict[str, set] = {}
    for group in cells.values():
        labels.setdefault(column_label(group[0], False), set()).add(group[0].set_sha256)
    out = []
    for key in sorted(cells, key=lambda c: (c[0], c[1], column_order(cells[c][0]))):
        group = cells[key]
        evaluations = []
        for run in group:
            evaluations.append(evaluate_run(run, spec, on_evaluate=progress))
        ambiguous = len(labels[column_label(group[0], False)]) > 1
        out.append(Cell(group, evaluations, column_label(group[0], ambiguous)))
    return out


def table(cells: list[Cell], spec: EvalSpec) -> str:
    """Table 2's layout in Markdown: rows task: character, a column per model (set, mode,
    start), cells mean +- sample std (n seeds) of the evaluated reward per step; the row's
    budget and random actions' figure beside; then the paper's figures for these rows and
    models, and each cell's learning speed (``Cell.learning_speed``)."""
    ordered = sorted({c.label: c.first for c in cells}.items(), key=lambda item: column_order(item[1]))
    columns = [label for label, _ in ordered]
    rows = list(dict.fromkeys(c.first.row for c in cells))
    lines = ["| task: character | budget | " + " | ".join(columns) + " | random actions |",
             "|---" * (len(columns) + 3) + "|"]
    for row in rows:
        mine = {c.label: c for c in cells if c.first.row == row}
        any_cell = next(iter(mine.values()))
        best = max(c.summary()["reward_per_step"]["mean"] for c in mine.values())
        entries = []
        for label in columns:
            cell = mine.get(label)
            if cell is None:
                entries.append("-")
                continue
            s = cell.summary()["reward_per_step"]
            spread = f" ± {s['std']:.3f}" if len(cell.runs) > 1 else ""
            text = f"{s['mean']:.3f}{spread}"
            text = f"**{text}**" if len(mine) > 1 and s["mean"] == best else text
            entries.append(f"{text} ({len(cell.runs)} seed{'s' if len(cell.runs) > 1 else ''})")
        random = any_cell.evaluations[0]["random"]["reward_per_step"]
        lines.append(f"| {row[0]}: {row[1]} | {any_cell.first.budget:,} | " + " | ".join(entries)
                     + f" | {random:.3f} |")
    lines.append("")
    lines.append(f"Evaluated reward per step in [0, 1]: mean ± sample std over seeds, each seed's policy played "
                 f"deterministically for {spec.episodes} episodes ({spec.num_envs} environments, seed {spec.seed}); "
                 "random actions: uniform in [-1, 1], the same episodes; the best of a row in bold.")
    models = list(dict.fromkeys(run.model for _, run in ordered if run.model in MODEL_ORDER))
    paper_rows = [row for row in rows if row in PAPER_TABLE2]
    if models and paper_rows:
        lines += ["", "The paper's Table 2 for these rows and models (its budgets, not ours; mean ± std):", "",
                  "| task: character | " + " | ".join(models) + " |", "|---" * (len(models) + 1) + "|"]
        for row in paper_rows:
            figures_ = [paper_figure(row, m) for m in models]
            lines.append(f"| {row[0]}: {row[1]} | " + " | ".join("-" if f is None else f"{f[0]:.3f} ± {f[1]:.3f}"
                                                                for f in figures_) + " |")
    lines += ["", "Learning speed, Figure 9's curves read at a quarter, half and all of the budget: the training "
              "reward per step in [0, 1] (stochastic actions, as trained), the mean of the iterations in the tenth of the "
              "budget ending there, mean ± sample std over seeds:", "",
              "| task: character | column | " + " | ".join(f"{f:.0%} of the budget" for f in SPEED_AT) + " |",
              "|---" * (len(SPEED_AT) + 2) + "|"]
    for row in rows:
        mine = {c.label: c for c in cells if c.first.row == row}
        for label in (label for label in columns if label in mine):
            speed = mine[label].learning_speed
            lines.append(f"| {row[0]}: {row[1]} | {label} | " + " | ".join(
                "-" if math.isnan(v["mean"]) else f"{v['mean']:.3f}" + ("" if math.isnan(v["std"]) else f" ± {v['std']:.3f}")
                for v in speed.values()) + " |")
    return "\n".join(lines)


def table_csv(cells: list[Cell]) -> str:
    """The cells as CSV, one line each: what they trained, the seeds, the reward per step's mean
    and sample std over seeds (empty for one seed), random actions', and the learning speed's
    mean and std at each of ``SPEED_AT`` (``train_25pct_mean``, ...; empty where NaN)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "character", "column", "model", "k", "primitive_set", "primitive_set_sha256", "mode", "start",
                "budget", "seeds", "n", "reward_mean", "reward_std", "random_reward",
                *(f"train_{f:.0%}_{k}".replace("%", "pct") for f in SPEED_AT for k in ("mean", "std"))])

    def number(v: float) -> str:
        return "" if math.isnan(v) else repr(v)

    for c in cells:
        r, s = c.first, c.summary()["reward_per_step"]
        w.writerow([r.task, r.character, c.label, r.model, "" if r.k is None else r.k, r.set_label, r.set_sha256, r.mode,
                    r.start, r.budget, " ".join(map(str, c.seeds)), len(c.runs), repr(s["mean"]),
                    number(s["std"]), repr(c.evaluations[0]["random"]["reward_per_step"]),
                    *(number(v[k]) for v in c.learning_speed.values() for k in ("mean", "std"))])
    return buf.getvalue()


def curve(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """The run's learning curve from metrics.csv: environment steps (S,) and the training reward
    per step in [0, 1] (S,) (the holdout Ant's normalised figure, as ``transfer.task_figures``)."""
    rows = read_metrics(RunFolder(run.path).metrics)
    if not rows:
        raise ValueError(f"{RunFolder(run.path).metrics}: no metrics rows")
    key = "normalized_reward" if "normalized_reward" in rows[0] else "reward"
    return (np.array([r["samples"] for r in rows], dtype=float), np.array([r[key] for r in rows], dtype=float))


def iteration_minutes(path: str | Path) -> float | None:
    """Minutes the run's PPO iterations took, from its metrics.csv (each row's batch over its
    samples/s: collection and update, whichever process trained it, resumes included; start-up,
    checkpoints and evaluation not counted). None when the folder has no metrics rows, or a row
    has no rate."""
    rows = read_metrics(RunFolder(path).metrics)
    if not rows or not all(r.get("samples_per_s", 0) > 0 for r in rows):   # NaN compares False too
        return None
    samples = [0] + [r["samples"] for r in rows]
    return sum((b - a) / r["samples_per_s"] for a, b, r in zip(samples, samples[1:], rows)) / 60


def mean_curve(runs: list[Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps (S,), mean (S,) and sample std (S,; NaN for one run) of the runs' curves on the first
    run's steps up to the shortest run's last one (others linearly interpolated)."""
    curves = [curve(r) for r in runs]
    end = min(x[-1] for x, _ in curves)
    steps = curves[0][0][curves[0][0] <= end]
    ys = np.stack([np.interp(steps, x, y) for x, y in curves])
    std = ys.std(axis=0, ddof=1) if len(runs) > 1 else np.full(len(steps), np.nan)
    return steps, ys.mean(axis=0), std


def plot_curves(cells: list[Cell], path: str | Path) -> Path:
    """Figure 9's learning curves: a panel per row (task: character), a line per cell (mean over
    seeds of the training reward per step, +-1 sample std band), x = environment steps. Written
    atomically as PNG; returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import EngFormatter
    rows = list(dict.fromkeys(c.first.row for c in cells))
    width = min(len(rows), 4)
    height = math.ceil(len(rows) / width)
    fig, axes = plt.subplots(height, width, figsize=(4.5 * width, 3.6 * height), squeeze=False)
    for ax, row in zip(axes.flat, rows):
        for cell in (c for c in cells if c.first.row == row):
            steps, mean, std = mean_curve(cell.runs)
            line, = ax.plot(steps, mean, label=f"{cell.label} (n={len(cell.runs)})")
            if len(cell.runs) > 1:
                ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.25, linewidth=0)
        ax.set_title(f"{row[0]}: {row[1]}")
        ax.set_xlabel("environment steps"), ax.set_ylabel("reward per step")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 200k, 1M
        ax.set_ylim(0, 1), ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(rows):]:
        ax.set_visible(False)
    fig.suptitle("training reward per step: mean over seeds, band ±1 sample std", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path
