"""Pre-training the hierarchical model (the supplement's E.4): one primitive per clip list, each
trained by imitation of its clips alone, then the primitives assembled into one primitive set
of model ``hierarchical`` (``policies.HierarchicalPolicy``).

``pretrain_hierarchical`` trains primitive i as a k = 1 ``hierarchical`` policy (one
Scratch-sized network on the state; nothing to choose, no gating) with ``pretrain`` into
``OUT/primitive_I/`` (seed ``seed + i``, ``budget`` environment steps each; a finished one is
kept, an unfinished one resumed), then ``assemble`` stacks them into ``OUT/primitives/``: the k
networks as (k, in, out) weights, the state normaliser of all their samples pooled (Chan's
formula over their counts: the gating and value see it) and per primitive the affine map from
that normalisation to its own (``primitive_in_scale``/``primitive_in_shift``, so each primitive
sees its inputs as in its pre-training, up to float32 rounding and states the pooled
normaliser clips). The paper's set is 7 primitives: 1 walk forward, 3 turns right at different
rates, 3 left (README: the command for the locomotion corpus).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Callable

import torch

from . import primitive_set as psets
from .config import PPOConfig
from .run_folder import RunFolder

#: The tensors each primitive contributes, stacked along the first (primitive) dimension.
PRIMITIVE_TENSORS = ("primitive_w0", "primitive_b0", "primitive_w1", "primitive_b1", "primitive_w2", "primitive_b2")


def primitive_clips(corpus: list[Path], lists: list[str] | None) -> list[list[Path]]:
    """The clips of each primitive: ``lists`` holds one comma-separated list per primitive, each
    name a clip of ``corpus`` (by file name or stem) or a path; None: every clip of the corpus
    is one primitive. A name that matches no clip is a ValueError naming it."""
    if lists is None:
        if not corpus:
            raise ValueError("no clips: give --clips (one primitive per clip) or --primitive-clips")
        return [[c] for c in corpus]
    by_name = {}
    for c in corpus:
        by_name.setdefault(c.name, c), by_name.setdefault(c.stem, c)
    out = []
    for i, entry in enumerate(lists):
        names = [n.strip() for n in entry.split(",") if n.strip()]
        if not names:
            raise ValueError(f"primitive {i}: an empty clip list")
        clips = []
        for n in names:
            path = by_name.get(n) or (Path(n) if Path(n).is_file() else None)
            if path is None:
                known = ", ".join(sorted(c.name for c in corpus)) or "none given"
                raise ValueError(f"primitive {i}: clip {n!r} is neither a clip of --clips ({known}) nor a file")
            clips.append(path)
        out.append(clips)
    return out


def primitive_config(config: PPOConfig, i: int) -> PPOConfig:
    """The PPO config of primitive ``i``: ``config`` with one primitive (k = 1) and seed + i."""
    options = {**config.policy_options, "k": 1}
    return dataclasses.replace(config, policy="hierarchical", policy_options=options, seed=config.seed + i).validate()


def pretrain_hierarchical(character: str, primitives: list[list[Path]], config: PPOConfig, out_dir: str | Path, *,
                          resume: bool = False, progress: bool = True, backend: str = "native", device: str = "cpu",
                          licence: str | None = None,
                          on_iteration: Callable[[dict], bool | None] | None = None) -> dict:
    """Train one primitive per clip list of ``primitives`` (``config.budget`` environment steps
    each, ``primitive_config``) into ``out_dir/primitive_I/``, then assemble the set
    ``out_dir/primitives/`` (k = len(primitives)). With ``resume`` a primitive whose set is there
    is kept and one with a checkpoint continues from it; without, a folder that holds a run is
    refused (as ``pretrain`` does). Returns per primitive its final metrics, the total
    environment steps and the set's path (None if a run was stopped)."""
    from .pretrain import pretrain
    if config.policy != "hierarchical":
        raise ValueError(f"the preset trains {config.policy!r}, not 'hierarchical'")
    if not primitives:
        raise ValueError("a hierarchical model needs at least one primitive")
    out = Path(out_dir)
    results, sets = [], []
    for i, clips in enumerate(primitives):
        folder = RunFolder(out / f"primitive_{i}")
        done = (folder.primitives / psets.MANIFEST).is_file()
        if done and resume:
            manifest = psets.read_manifest(folder.primitives)
            results.append({"clips": [str(c) for c in clips], "samples": manifest["samples"],
                            "final_metrics": manifest.get("final_metrics") or {}})
            sets.append(folder.primitives)
            continue
        result = pretrain(character, clips, primitive_config(config, i), folder.path,
                          resume=resume and folder.checkpoint.is_file(), progress=progress, backend=backend,
                          device=device, licence=licence, on_iteration=on_iteration)
        if result["stopped"]:
            return {"primitives": results, "samples": sum(r["samples"] for r in results) + result["samples"],
                    "set": None, "stopped": True}
        results.append({"clips": [str(c) for c in clips], "samples": result["samples"],
                        "final_metrics": {k: v for k, v in result.items() if isinstance(v, (int, float))}})
        sets.append(Path(result["primitives"]))
    info = {"budget": config.budget, "licence": licence,
            "primitives": [{"clips": r["clips"], "samples": r["samples"], "final_metrics": r["final_metrics"]}
                           for r in results]}
    pset = assemble(sets, RunFolder(out).primitives, config, info)
    return {"primitives": results, "samples": sum(r["samples"] for r in results), "set": str(pset), "stopped": False}


def pooled_norm(norms: list[dict]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(mean, var, count) of the samples of every normaliser in ``norms`` (their ``mean``,
    ``var``, ``count`` float64 tensors) together: Chan's parallel formula."""
    count = sum(n["count"] for n in norms)
    mean = sum(n["mean"] * n["count"] for n in norms) / count
    var = sum((n["var"] + (n["mean"] - mean) ** 2) * n["count"] for n in norms) / count
    return mean, var, count


def assemble(sets: list[Path], out: Path, config: PPOConfig, info: dict) -> Path:
    """The primitive set of model ``hierarchical`` (k = len(sets)) from one-primitive sets of
    one character and sizes, written into ``out`` (safetensors + manifest, ``export_primitives``)."""
    from . import policies
    from .checkpoints import prefixed
    from .normalizers import RunningNorm
    from .pretrain import file_hashes
    loaded = [psets.load_primitives(s) for s in sets]
    first = loaded[0][1]
    for (tensors, manifest), where in zip(loaded, sets):
        name, options = psets.model_of(manifest)
        if name != "hierarchical" or manifest["k"] != 1:
            raise ValueError(f"{where}: a {name} set of k {manifest['k']}, not one hierarchical primitive")
        for key in ("character", "state_size", "goal_size", "action_size"):
            if manifest[key] != first[key]:
                raise ValueError(f"{where}: {key} {manifest[key]!r}, the first primitive's is {first[key]!r}")
    norms = [prefixed(t, "state_norm.") for t, _ in loaded]
    mean, var, count = pooled_norm(norms)
    eps = RunningNorm(1).eps
    options = {**psets.model_of(first)[1], "k": len(sets)}
    policy = policies.build("hierarchical", first["state_size"], first["goal_size"], first["action_size"], **options)
    stacked = {n: torch.cat([t[n] for t, _ in loaded]) for n in PRIMITIVE_TENSORS}
    own_std = torch.stack([torch.sqrt(n["var"] + eps) for n in norms])
    stacked["primitive_in_scale"] = (torch.sqrt(var + eps) / own_std).float()
    stacked["primitive_in_shift"] = ((mean - torch.stack([n["mean"] for n in norms])) / own_std).float()
    policy.load_state_dict(stacked, strict=False)
    state_norm = RunningNorm(first["state_size"], config.obs_clip)
    state_norm.mean.copy_(mean), state_norm.var.copy_(var), state_norm.count.copy_(count)
    clips = [c for m in info["primitives"] for c in m["clips"]]
    finals = [m["final_metrics"] for m in info["primitives"]]
    keys = [k for k in finals[0] if all(isinstance(f.get(k), (int, float)) for f in finals)]
    manifest_info = {"character": first["character"], "task": first["task"], "policy": "hierarchical",
                     "policy_options": options, "state_size": first["state_size"], "goal_size": first["goal_size"],
                     "action_size": first["action_size"], "clips": file_hashes(list(dict.fromkeys(clips))),
                     "budget": info["budget"], "samples": sum(m["samples"] for m in info["primitives"]),
                     # the mean over primitives of each one's last training row
                     "final_metrics": {k: float(sum(f[k] for f in finals) / len(finals)) for k in keys
                                       if not math.isnan(sum(f[k] for f in finals))},
                     "primitives": info["primitives"], "licence": info.get("licence")}
    return psets.export_primitives(policy, state_norm, manifest_info, out)
