"""A pre-trained primitive set: the frozen MCP primitives and the state normaliser they expect.

``out_dir/primitives.safetensors`` holds the MCP primitive parameters (those whose names start
with ``primitive_``) and ``state_norm.mean``/``var``/``count``; ``out_dir/manifest.json`` says
what they are for (character, k, sizes, the clip corpus with SHA-256 hashes, the training budget,
the final metrics, the format version). ``load_primitives`` refuses a set made for another
character or other sizes, naming the field.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from primo.files import atomic_write_bytes, atomic_write_text

FORMAT_VERSION = 1
WEIGHTS, MANIFEST = "primitives.safetensors", "manifest.json"


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def export_primitives(policy: torch.nn.Module, normaliser, manifest_info: dict, out_dir: str | Path) -> Path:
    """Write the primitive set of ``policy`` (an MCP policy) and ``normaliser`` (a RunningNorm of
    the state, or None) into ``out_dir``; returns the folder. ``manifest_info``: character,
    state_size, goal_size, action_size, clips, budget, final_metrics, ... (k comes from the policy)."""
    from safetensors.torch import save
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tensors = {n: p.detach().clone().contiguous() for n, p in policy.named_parameters() if n.startswith("primitive_")}
    if not tensors:
        raise ValueError("the policy has no primitive_ parameters: only an MCP policy exports a primitive set")
    if normaliser is not None:
        tensors.update({f"state_norm.{k}": v.clone() for k, v in normaliser.state_dict().items()})
    manifest = {"format_version": FORMAT_VERSION, **manifest_info, "k": int(getattr(policy, "k")),
                "normaliser": normaliser is not None, "tensors": sorted(tensors)}
    atomic_write_bytes(out / WEIGHTS, save(tensors, metadata={"format_version": str(FORMAT_VERSION)}))
    atomic_write_text(out / MANIFEST, json.dumps(_json_safe(manifest), indent=2) + "\n")
    return out


def load_primitives(path: str | Path, character: str | None = None, state_size: int | None = None,
                    action_size: int | None = None, k: int | None = None) -> tuple[dict, dict]:
    """(tensors, manifest) of the primitive set in folder ``path`` (or its manifest.json /
    primitives.safetensors). Given expectations are checked: a mismatch is a ValueError naming
    the field."""
    from safetensors.torch import load_file
    folder = Path(path)
    if folder.is_file():
        folder = folder.parent
    manifest_path = folder / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{manifest_path}: not JSON ({e})") from None
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{manifest_path}: format_version {manifest.get('format_version')!r}, "
                         f"this primo reads {FORMAT_VERSION}")
    for name, want in (("character", character), ("state_size", state_size), ("action_size", action_size), ("k", k)):
        if want is not None and manifest.get(name) != want:
            raise ValueError(f"{manifest_path}: primitive set for {name} {manifest.get(name)!r}, expected {want!r}")
    tensors = load_file(str(folder / WEIGHTS))
    missing = set(manifest.get("tensors", [])) - set(tensors)
    if missing:
        raise ValueError(f"{folder / WEIGHTS}: missing tensors {', '.join(sorted(missing))}")
    return tensors, manifest
