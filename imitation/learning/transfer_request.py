"""A transfer request checked before anything heavy is built: ``validate_request`` and the PPO
config of a transfer run (``transfer_config``), with errors naming the offending field
(``FieldError``): the CLI and the job service report them as such. Imports neither torch nor
MuJoCo (the service's API process validates every job with it).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from imitation.envs import tasks

from . import primitive_set as psets
from .config import PPOConfig, load_preset

MODES = ("gating", "gating+primitives")
DEFAULT_PRESET = "fast_transfer"
#: PPOConfig fields a request may not override: the policy is fixed by the primitive set.
FIXED_FIELDS = ("policy", "policy_options", "budget", "seed")


class FieldError(ValueError):
    """A bad request field: ``field`` (e.g. "task", "overrides.policy_lr") and ``message``."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


def transfer_config(preset: str, overrides: dict | None, budget: int, seed: int, manifest: dict) -> PPOConfig:
    """The PPO config of a transfer run: the preset, then the overrides (PPOConfig fields but
    the fixed ones), then budget, seed and the primitive set's model with its transfer options
    (``primitive_set.transfer_options``). Errors are FieldErrors."""
    try:
        config = load_preset(preset)
    except (ValueError, OSError) as e:
        raise FieldError("preset", str(e)) from None
    fields = {f.name: f for f in dataclasses.fields(PPOConfig)}
    if not isinstance(overrides or {}, dict):
        raise FieldError("overrides", "must be an object of PPO settings")
    for key, value in (overrides or {}).items():
        if key not in fields or key in FIXED_FIELDS:
            allowed = ", ".join(n for n in fields if n not in FIXED_FIELDS)
            raise FieldError(f"overrides.{key}", f"unknown or fixed setting; allowed: {allowed}")
        default = getattr(config, key)
        converted = _as_type_of(default, value)
        if converted is None:
            raise FieldError(f"overrides.{key}", f"expected a {type(default).__name__}, got {value!r}")
        config = dataclasses.replace(config, **{key: converted})
    config = dataclasses.replace(config, budget=budget, seed=seed, policy=psets.model_of(manifest)[0],
                                 policy_options=psets.transfer_options(manifest))
    try:
        return config.validate()
    except ValueError as e:
        name = str(e).split()[0]
        if name in ("budget", "seed"):  # the request's own fields, not overrides
            raise FieldError(name, str(e).removeprefix(f"{name} ")) from None
        raise FieldError(f"overrides.{name}" if name in fields else "overrides", str(e)) from None


def _as_type_of(default, value):
    """``value`` as the type of ``default`` (bool, int, float or str; a whole float is an int),
    or None where it is not one."""
    if isinstance(default, bool) or isinstance(value, bool):
        return value if type(value) is type(default) else None
    if isinstance(default, str) or isinstance(value, str):
        return value if isinstance(default, str) and isinstance(value, str) else None
    if not isinstance(value, (int, float)):
        return None
    if isinstance(default, int):
        return int(value) if float(value).is_integer() else None
    return float(value)


def validate_request(task: str, primitive_set: str | Path, mode: str = "gating", budget: int = 1,
                     preset: str = DEFAULT_PRESET, overrides: dict | None = None, seed: int = 0,
                     start: str = "default") -> dict:
    """Check a transfer request; returns the primitive set's manifest (with ``path`` added, and
    ``corpus``: the clip files of a reference start, else []). Raises FieldError for an unknown
    task or mode, a budget below 1, a primitive set that does not exist or was made for a
    character the task does not have, an unknown preset or override, a start the task does not
    have or a reference start over a set whose corpus is not here (missing or changed files)."""
    transfer_tasks = tasks.names(transfer=True)
    if task not in transfer_tasks:
        raise FieldError("task", f"unknown transfer task {task!r}; known: {', '.join(transfer_tasks)}")
    if mode not in MODES:
        raise FieldError("mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise FieldError("budget", f"must be a whole number of environment steps >= 1, got {budget!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise FieldError("seed", f"must be an integer, got {seed!r}")
    try:
        folder = psets.resolve(primitive_set)
        manifest = psets.read_manifest(folder)
    except (ValueError, OSError) as e:
        raise FieldError("primitive_set", str(e)) from None
    characters = tasks.get(task).characters
    if manifest["character"] not in characters:
        raise FieldError("primitive_set", f"the set is for the {manifest['character']}; task {task!r} is for "
                                          f"{', '.join(characters)}")
    model = psets.model_of(manifest)[0]
    if model in psets.WHOLE_MODELS and mode != "gating+primitives":
        raise FieldError("mode", f"a {model} set is trained whole on the transfer task: mode must be gating+primitives")
    transfer_config(preset, overrides, budget, seed, manifest)
    starts = tasks.get(task).starts
    if start not in starts:
        raise FieldError("start", f"task {task!r} starts its episodes as {' or '.join(map(repr, starts))}, "
                                  f"not {start!r}")
    corpus = []
    if start == "reference":
        try:
            corpus = [str(c) for c in psets.corpus_clips(manifest)]
        except ValueError as e:
            raise FieldError("start", f"the set {folder.name!r}: {e}") from None
        if not corpus:
            raise FieldError("start", f"the set {folder.name!r} was pre-trained on no clips: no reference states")
    return {**manifest, "path": str(folder), "corpus": corpus}
