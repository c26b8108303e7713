"""A pre-trained primitive set: the part of a pre-trained model that transfer reuses (its
``primitive_*`` parameters: MCP's or MOE's primitives, the latent model's pi, the finetune
network; ``policies``) and the state normaliser they expect.

A set is a folder:

- ``primitives.safetensors``: the ``primitive_*`` parameters and ``state_norm.mean``/``var``/``count``;
- ``pretrain_gating.safetensors`` (optional): the rest of the pre-trained policy (``gate_*``:
  MCP's or MOE's gating network, the latent model's encoder q(w | g); none for finetune) and the
  goal normaliser (``goal_norm.*``), so that the set can be evaluated on its pre-training task
  (``primo eval --primitives``); transfer tasks never use it;
- ``manifest.json``: what they are for (character, task, the model (``policy``, absent in sets
  of MCP written before other models existed) and its ``policy_options``, k (MCP, MOE; else null),
  sizes, the clip corpus with SHA-256 hashes, the training budget, the final metrics, the versions
  of Python, numpy, MuJoCo, torch and primo it was trained under, the format version).

``load_primitives`` refuses a set made for another character or other sizes, naming the field.
Sets bundled with primo live in ``imitation/primitive_sets/NAME/`` and are found by name
(``resolve``).
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import platform
from pathlib import Path

from primo.files import atomic_write_bytes, atomic_write_text

FORMAT_VERSION = 1
WEIGHTS, MANIFEST, PRETRAIN_GATING = "primitives.safetensors", "manifest.json", "pretrain_gating.safetensors"
BUNDLED = Path(__file__).resolve().parent.parent / "primitive_sets"
#: The models that pre-train a primitive set (``policies``' names).
MODELS = ("mcp", "moe", "latent", "finetune", "hierarchical", "option_critic")
#: The models a transfer task trains whole (section E.3's Finetune: no frozen part), so their one
#: transfer mode is gating+primitives.
WHOLE_MODELS = ("finetune",)


def model_of(manifest: dict) -> tuple[str, dict]:
    """A set's model and its pre-training options (sets written before the field: MCP, k)."""
    name = manifest.get("policy") or "mcp"
    options = manifest.get("policy_options")
    return name, dict(options) if isinstance(options, dict) else {"k": manifest.get("k")}


def transfer_options(manifest: dict) -> dict:
    """The options of the network a transfer task builds over the set (``policies.build``): the
    pre-training ones, plus for the latent model the transfer encoder q'(w | s, g) and for
    finetune the goal size it was pre-trained with (its inputs the new goal is injected beside)."""
    name, options = model_of(manifest)
    if name == "latent":
        return {**options, "encoder": "state_goal"}
    if name == "finetune":
        return {**options, "pretrain_goal_size": manifest["goal_size"]}
    return options


def primitive_shapes(manifest: dict) -> dict[str, tuple]:
    """The shapes the manifest's sizes fix of the set's first and last ``primitive_*`` tensors."""
    name, options = model_of(manifest)
    S, A, k = manifest["state_size"], manifest["action_size"], manifest.get("k")
    if name == "mcp":
        return {"primitive_encoder.0.weight": (512, S), "primitive_hidden": (k, 256, 256),
                "primitive_heads": (k, 256, 2 * A)}
    if name == "moe":
        return {"primitive_trunk.0.weight": (1024, S), "primitive_heads": (k, 512, 2 * A)}
    if name == "hierarchical":
        return {"primitive_w0": (k, S, 1024), "primitive_w2": (k, 512, A), "primitive_in_scale": (k, S)}
    if name == "option_critic":
        return {"primitive_trunk.0.weight": (1024, S), "primitive_heads": (k, 512, 2 * A), "primitive_term": (k, 512)}
    if name == "latent":
        return {"primitive_policy.0.0.weight": (1024, S + options.get("latent_size", 8)),
                "primitive_policy.1.weight": (A, 512)}
    return {"primitive_net.0.0.weight": (1024, S + manifest["goal_size"]), "primitive_net.1.weight": (A, 512)}


def json_safe(value):
    """``value`` with non-finite floats as None (JSON has no NaN), through dicts and lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def software_versions() -> dict:
    """What a set was trained under: Python, numpy, MuJoCo, torch, primo (None if not installed)."""
    def version(package: str) -> str | None:
        try:
            return importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            return None
    return {"python": platform.python_version(), **{p: version(p) for p in ("numpy", "mujoco", "torch", "primo")}}


def export_primitives(policy, normaliser, manifest_info: dict, out_dir: str | Path,
                      goal_norm=None) -> Path:
    """Write the primitive set of ``policy`` (a model of ``MODELS``) and ``normaliser`` (a
    RunningNorm of the state, or None) into ``out_dir``; returns the folder. ``manifest_info``:
    character, policy, policy_options, state_size, goal_size, action_size, clips, budget,
    final_metrics, ... (k comes from the policy). With ``goal_norm`` (the pre-training goal's
    RunningNorm) the rest of the pre-trained policy (``gate_*``) is written too. Tensors are
    written from CPU copies, whatever device the policy is on."""
    from safetensors.torch import save

    from .checkpoints import cpu_copy
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = dict(policy.named_parameters())
    tensors = {n: cpu_copy(p) for n, p in params.items() if n.startswith("primitive_")}
    if not tensors:
        raise ValueError(f"the policy has no primitive_ parameters: only {', '.join(MODELS)} export a primitive set")
    if normaliser is not None:
        tensors.update({f"state_norm.{k}": cpu_copy(v) for k, v in normaliser.state_dict().items()})
    gating = {}
    if goal_norm is not None:
        gating = {n: cpu_copy(p) for n, p in params.items() if n.startswith("gate_")}
        gating.update({f"goal_norm.{k}": cpu_copy(v) for k, v in goal_norm.state_dict().items()})
    k = getattr(policy, "k", None)
    manifest = {"format_version": FORMAT_VERSION, **manifest_info, "k": None if k is None else int(k),
                "normaliser": normaliser is not None, "tensors": sorted(tensors),
                "pretrain_gating": PRETRAIN_GATING if gating else None, "versions": software_versions()}
    if gating:
        atomic_write_bytes(out / PRETRAIN_GATING, save(gating, metadata={"format_version": str(FORMAT_VERSION)}))
    atomic_write_bytes(out / WEIGHTS, save(tensors, metadata={"format_version": str(FORMAT_VERSION)}))
    manifest["sha256"] = hashlib.sha256((out / WEIGHTS).read_bytes()).hexdigest()
    atomic_write_text(out / MANIFEST, json.dumps(json_safe(manifest), indent=2) + "\n")
    return out


def bundled_sets() -> dict[str, Path]:
    """The primitive sets shipped with primo: name -> folder."""
    if not BUNDLED.is_dir():
        return {}
    return {p.name: p for p in sorted(BUNDLED.iterdir()) if (p / MANIFEST).is_file()}


def resolve(name_or_path: str | Path) -> Path:
    """The folder of a primitive set given as a folder (or a file in it) or a bundled set's name."""
    path = Path(name_or_path)
    if path.is_file():
        path = path.parent
    if (path / MANIFEST).is_file():
        return path
    bundled = bundled_sets()
    if str(name_or_path) in bundled:
        return bundled[str(name_or_path)]
    known = ", ".join(bundled) or "none"
    raise ValueError(f"{name_or_path}: not a primitive set folder (no {MANIFEST}) nor a bundled set (bundled: {known})")


def read_manifest(path: str | Path) -> dict:
    """The manifest of the set at ``path`` (folder, file in it, or bundled name), checked for format."""
    manifest_path = resolve(path) / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{manifest_path}: not JSON ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format_version") != FORMAT_VERSION:
        got = manifest.get("format_version") if isinstance(manifest, dict) else None
        raise ValueError(f"{manifest_path}: format_version {got!r}, this primo reads {FORMAT_VERSION}")
    model = manifest.get("policy") or "mcp"
    if model not in MODELS:
        raise ValueError(f"{manifest_path}: field 'policy' is {model!r}; a primitive set is one of {', '.join(MODELS)}")
    if "policy_options" in manifest and not isinstance(manifest["policy_options"], dict):
        raise ValueError(f"{manifest_path}: field 'policy_options' is not an object")
    if not isinstance(manifest.get("licence"), (str, type(None))):
        raise ValueError(f"{manifest_path}: field 'licence' is not a string (or null: none stated)")
    needed = [("character", str), ("state_size", int), ("action_size", int)]
    needed += [("k", int)] if model in ("mcp", "moe", "hierarchical", "option_critic") else []
    needed += [("goal_size", int)] if model == "finetune" else []
    for name, kind in needed:
        if not isinstance(manifest.get(name), kind) or isinstance(manifest.get(name), bool):
            raise ValueError(f"{manifest_path}: field {name!r} missing or not a {kind.__name__}")
    return manifest


def corpus_clips(manifest: dict) -> list[Path]:
    """The clip files a set was pre-trained on (its manifest's ``clips``), each found as recorded
    (relative to the working directory) or relative to the project's root, and checked against
    the content hash the manifest records. A clip that is missing or has changed is a
    ValueError naming it; a set pre-trained without clips (the Ant's) has an empty corpus."""
    from motion.formats import content_sha256

    root = BUNDLED.parent.parent
    found = []
    for entry in manifest.get("clips") or []:
        recorded = Path(entry["file"])
        path = next((p for p in (recorded, root / recorded) if p.is_file()), None)
        if path is None:
            raise ValueError(f"clip {entry['file']!r} of the set's corpus is not found (here or under {root})")
        if content_sha256(path) != entry["content_sha256"]:
            raise ValueError(f"clip {str(path)!r} is not the one the set was trained on (its content hash differs)")
        found.append(path)
    return found


def check_primitives(path: str | Path, character: str | None = None, state_size: int | None = None,
                     action_size: int | None = None, k: int | None = None) -> tuple[Path, dict]:
    """(folder, manifest) of the primitive set at ``path`` (folder, its manifest.json or
    primitives.safetensors, or a bundled set's name), checked as ``load_primitives`` reads it
    but without loading a tensor (no torch: the service checks uploads with it). Given
    expectations are checked: a mismatch is a ValueError naming the field; so are missing or
    misshapen tensors."""
    from safetensors import SafetensorError, safe_open
    folder = resolve(path)
    manifest = read_manifest(folder)
    for name, want in (("character", character), ("state_size", state_size), ("action_size", action_size), ("k", k)):
        if want is not None and manifest.get(name) != want:
            raise ValueError(f"{folder / MANIFEST}: primitive set for {name} {manifest.get(name)!r}, expected {want!r}")
    try:
        with safe_open(str(folder / WEIGHTS), framework="numpy") as f:
            shapes = {name: tuple(f.get_slice(name).get_shape()) for name in f.keys()}
    except (SafetensorError, OSError) as e:
        raise ValueError(f"{folder / WEIGHTS}: not a readable safetensors file ({e})") from None
    missing = set(manifest.get("tensors", [])) - set(shapes)
    if missing:
        raise ValueError(f"{folder / WEIGHTS}: missing tensors {', '.join(sorted(missing))}")
    for name, shape in primitive_shapes(manifest).items():
        if shapes.get(name) != shape:
            got = shapes[name] if name in shapes else "missing"
            raise ValueError(f"{folder / WEIGHTS}: tensor {name} is {got}, the manifest's sizes need {shape}")
    return folder, manifest


def load_primitives(path: str | Path, character: str | None = None, state_size: int | None = None,
                    action_size: int | None = None, k: int | None = None) -> tuple[dict, dict]:
    """(tensors, manifest) of the primitive set at ``path``, checked by ``check_primitives``."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file
    folder, manifest = check_primitives(path, character, state_size, action_size, k)
    try:
        return load_file(str(folder / WEIGHTS)), manifest
    except (SafetensorError, OSError) as e:
        raise ValueError(f"{folder / WEIGHTS}: not a readable safetensors file ({e})") from None


def load_pretrain_gating(path: str | Path) -> dict:
    """The pre-training gating network's tensors (``gate_*``, ``goal_norm.*``) of a set; a set
    without one is a ValueError saying so."""
    from safetensors.torch import load_file
    folder = resolve(path)
    manifest = read_manifest(folder)
    if not manifest.get("pretrain_gating") or not (folder / PRETRAIN_GATING).is_file():
        raise ValueError(f"{folder}: this primitive set has no pre-training gating network, so it can only be "
                         "evaluated through a transfer task's gating (train one with a job)")
    return load_file(str(folder / PRETRAIN_GATING))


def composed_policy(path: str | Path, goal_size: int, gating: dict | None = None, pretraining: bool = False):
    """The set's model (``policies``) with the set's ``primitive_*`` tensors, its state
    normaliser, and the manifest. Built for a transfer task of ``goal_size`` (``transfer_options``)
    or, with ``pretraining``, as it was pre-trained (its pre-training task's goal). The ``gate_*``
    and value networks are fresh (seed them with ``torch.manual_seed`` first) unless ``gating``
    holds ``gate_*`` tensors of this goal size."""
    tensors, manifest = load_primitives(path)
    name, options = model_of(manifest)
    options = options if pretraining else transfer_options(manifest)
    policy, state_norm = model_policy(name, options, manifest, goal_size, tensors, gating, where=str(resolve(path)))
    return policy, state_norm, manifest


def model_policy(name: str, options: dict, sizes: dict, goal_size: int, primitives: dict, gating: dict | None = None,
                 where: str = "the set"):
    """The policy ``name`` with ``options`` and ``sizes`` (state_size, action_size) with the
    ``primitive_*`` tensors of ``primitives`` (and the ``gate_*`` ones of ``gating``), and the
    state normaliser saved in ``primitives`` (an identity one if none). Tensors that do not fit
    are a ValueError naming ``where``."""
    from . import policies
    from .normalizers import RunningNorm
    policy = policies.build(name, sizes["state_size"], goal_size, sizes["action_size"], **options)
    own = {k: v for k, v in primitives.items() if k.startswith("primitive_")}
    if gating:
        own.update({k: v for k, v in gating.items() if k.startswith("gate_")})
    missing = [n for n in own if n not in policy.state_dict()]
    if missing:
        raise ValueError(f"{where}: tensors {', '.join(missing)} do not belong to a {name} policy")
    try:
        policy.load_state_dict(own, strict=False)
    except RuntimeError as e:
        raise ValueError(f"{where}: {e}") from None
    has_norm = "state_norm.mean" in primitives
    state_norm = RunningNorm.from_tensors(primitives, "state_norm.") if has_norm else RunningNorm(sizes["state_size"])
    return policy, state_norm
