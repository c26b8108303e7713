"""Checkpoint I/O: one safetensors file of tensors (parameters, normalisers, optimiser state,
RNG states, the environments' snapshot) with JSON metadata (``primo``: format, iteration,
samples, config, optimiser scalars, env RNG, what the run is for). Written atomically at
iteration boundaries; read back for exact resume and evaluation. Keys are those of every
checkpoint primo has written (format 1)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from primo.files import atomic_write_bytes

CHECKPOINT_FORMAT = 1


def cpu_copy(t: torch.Tensor) -> torch.Tensor:
    """A checkpoint's copy of a tensor: detached, contiguous, on the CPU whatever device it lives
    on (checkpoints and exported sets are device-independent)."""
    return t.detach().to("cpu", copy=True).contiguous()


def prefixed(tensors: dict, prefix: str) -> dict:
    """The tensors named ``prefix...``, with the prefix taken off their names."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def env_state(env, state: np.ndarray, goal: np.ndarray) -> tuple[dict, dict]:
    """The environments' snapshot and current observations (numpy arrays, or torch tensors of an
    env with ``torch_arrays``) as checkpoint tensors and JSON."""
    arrays, meta = env.snapshot()
    arrays.update({"state": state, "goal": goal})
    return {f"env.{k}": cpu_copy(v) if torch.is_tensor(v) else torch.from_numpy(np.array(v))
            for k, v in arrays.items()}, meta


def restore_env(env, tensors: dict, meta: dict) -> tuple[np.ndarray, np.ndarray]:
    """Restore a checkpoint's environments; returns their observations (state, goal)."""
    arrays = {k: v.numpy() for k, v in prefixed(tensors, "env.").items()}
    env.restore(arrays, meta)
    return arrays["state"].copy(), arrays["goal"].copy()


def optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict, dict]:
    """An optimiser's state: per-parameter tensors (momentum buffers, Adam moments and steps) as
    tensors, the rest (param groups, scalar entries) as JSON."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for key, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}.{pid}.{key}"] = cpu_copy(v)
            else:
                scalars[f"{pid}.{key}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def load_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict, meta: dict) -> None:
    """Take back ``optimizer_tensors``' state (torch moves each tensor to its parameter's device)."""
    state: dict = {}
    for name, v in tensors.items():
        if name.startswith(prefix + "."):
            pid, key = name[len(prefix) + 1:].split(".", 1)
            state.setdefault(int(pid), {})[key] = v.clone()
    for name, v in meta["scalars"].items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def read_checkpoint(path: Path) -> tuple[dict, dict]:
    from safetensors.torch import load_file
    meta = read_checkpoint_meta(path)
    return load_file(str(path)), meta


def read_checkpoint_meta(path: Path) -> dict:
    """A checkpoint's metadata alone (character, task, samples, config, ...), without its tensors."""
    from safetensors import SafetensorError, safe_open
    try:
        with safe_open(str(path), "np") as f:
            meta = json.loads((f.metadata() or {})["primo"])
    except (KeyError, json.JSONDecodeError, OSError, SafetensorError) as e:
        raise ValueError(f"{path}: not a primo checkpoint ({type(e).__name__}: {e})") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a primo checkpoint of format {CHECKPOINT_FORMAT}")
    return meta


def write_checkpoint(path: Path, tensors: dict, meta: dict) -> None:
    from safetensors.torch import save
    atomic_write_bytes(path, save(tensors, metadata={"primo": json.dumps(meta)}))
