"""A pre-trained primitive set: the frozen MCP primitives and the state normaliser they expect.

A set is a folder:

- ``primitives.safetensors``: the MCP primitive parameters (names starting with ``primitive_``)
  and ``state_norm.mean``/``var``/``count``;
- ``pretrain_gating.safetensors`` (optional): the gating network the primitives were pre-trained
  with (``gate_*``) and its goal normaliser (``goal_norm.*``), so that the set can be evaluated on
  its pre-training task (``primo eval --primitives``); transfer tasks never use it;
- ``manifest.json``: what they are for (character, task, k, sizes, the clip corpus with SHA-256
  hashes, the training budget, the final metrics, the versions of Python, numpy, MuJoCo, torch
  and primo it was trained under, the format version).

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
    """Write the primitive set of ``policy`` (an MCP policy) and ``normaliser`` (a RunningNorm of
    the state, or None) into ``out_dir``; returns the folder. ``manifest_info``: character,
    state_size, goal_size, action_size, clips, budget, final_metrics, ... (k comes from the policy).
    With ``goal_norm`` (the pre-training goal's RunningNorm) the pre-training gating network is
    written too."""
    from safetensors.torch import save
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = dict(policy.named_parameters())
    tensors = {n: p.detach().clone().contiguous() for n, p in params.items() if n.startswith("primitive_")}
    if not tensors:
        raise ValueError("the policy has no primitive_ parameters: only an MCP policy exports a primitive set")
    if normaliser is not None:
        tensors.update({f"state_norm.{k}": v.clone() for k, v in normaliser.state_dict().items()})
    gating = {}
    if goal_norm is not None:
        gating = {n: p.detach().clone().contiguous() for n, p in params.items() if n.startswith("gate_")}
        gating.update({f"goal_norm.{k}": v.clone() for k, v in goal_norm.state_dict().items()})
    manifest = {"format_version": FORMAT_VERSION, **manifest_info, "k": int(getattr(policy, "k")),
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
    for name, kind in (("character", str), ("k", int), ("state_size", int), ("action_size", int)):
        if not isinstance(manifest.get(name), kind):
            raise ValueError(f"{manifest_path}: field {name!r} missing or not a {kind.__name__}")
    return manifest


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
    kk, S, A = manifest["k"], manifest["state_size"], manifest["action_size"]
    expected = {"primitive_encoder.0.weight": (512, S), "primitive_hidden": (kk, 256, 256),
                "primitive_heads": (kk, 256, 2 * A)}
    for name, shape in expected.items():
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


def composed_policy(path: str | Path, goal_size: int, gating: dict | None = None):
    """An MCP policy (``policies.MCPPolicy``) whose primitives are the set's, its state
    normaliser, and the manifest. The gating and value networks are fresh (seed them with
    ``torch.manual_seed`` first) unless ``gating`` holds ``gate_*`` tensors of this goal size."""
    tensors, manifest = load_primitives(path)
    policy, state_norm = mcp_policy(manifest, goal_size, tensors, gating, where=str(resolve(path)))
    return policy, state_norm, manifest


def mcp_policy(sizes: dict, goal_size: int, primitives: dict, gating: dict | None = None, where: str = "the set"):
    """An MCP policy of ``sizes`` (state_size, action_size, k) with the ``primitive_*`` tensors of
    ``primitives`` (and the ``gate_*`` ones of ``gating``), and the state normaliser saved in
    ``primitives`` (an identity one if none). Tensors that do not fit are a ValueError naming
    ``where``."""
    from . import policies
    from .normalizers import RunningNorm
    policy = policies.MCPPolicy(sizes["state_size"], goal_size, sizes["action_size"], k=sizes["k"])
    own = {k: v for k, v in primitives.items() if k.startswith("primitive_")}
    if gating:
        own.update({k: v for k, v in gating.items() if k.startswith("gate_")})
    missing = [n for n in own if n not in policy.state_dict()]
    if missing:
        raise ValueError(f"{where}: tensors {', '.join(missing)} do not belong to an MCP policy")
    try:
        policy.load_state_dict(own, strict=False)
    except RuntimeError as e:
        raise ValueError(f"{where}: {e}") from None
    has_norm = "state_norm.mean" in primitives
    state_norm = RunningNorm.from_tensors(primitives, "state_norm.") if has_norm else RunningNorm(sizes["state_size"])
    return policy, state_norm
