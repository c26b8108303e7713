"""The tasks a policy can be trained on, by name: what the trainer, the CLI and the job service
look up.

A task's batch env has the interface of ``ImitationEnv``: attributes ``num_envs``,
``state_size``, ``goal_size``, ``action_size``, ``sim``, ``rng``; ``reset(seed) -> (state (N, S),
goal (N, G))``; ``step(actions (N, A)) -> (state, goal, reward (N,), terminated (N,),
truncated (N,), info)`` with finished environments reset inside the step (their last
observations in ``info["final_state"]``/``info["final_goal"]``, their ids in ``info["done"]``)
and each reward term (N,) in ``info`` (``diagnostics``: the names of info arrays that are not
reward terms); ``snapshot() -> (arrays, json)`` and ``restore(arrays, json)`` for exact resume.
Rewards of the transfer tasks lie in [0, 1] per step. ``SnapshotEnv`` gives the task envs their
snapshots and ``reset``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Task:
    """name; characters it is defined for; make(character, num_envs, seed) -> batch env;
    transfer: whether it is a transfer task (a goal of its own over frozen primitives);
    description: one line for --help and the service's listing."""

    name: str
    characters: tuple[str, ...]
    make: Callable
    transfer: bool
    description: str


TASKS: dict[str, Task] = {}


class SnapshotEnv:
    """A batch env whose whole state is its simulations ``sim``, the arrays named in
    ``_snapshot_fields`` and its ``rng``: ``snapshot``/``restore`` and ``reset`` over
    ``_reset_envs(ids)`` and ``observe()``."""

    _snapshot_fields: tuple[str, ...] = ("steps",)

    def snapshot(self) -> tuple[dict[str, np.ndarray], dict]:
        """The environments' full state as arrays (simulations and scenes, task state) and JSON
        (the RNG), so that a restored env steps exactly as this one."""
        arrays = {f"sim.{k}": v for k, v in self.sim.snapshot().items()}
        arrays.update({k: np.array(getattr(self, k)) for k in self._snapshot_fields})
        return arrays, {"rng": self.rng.bit_generator.state}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Return to a ``snapshot``."""
        # Task state first: some of it (an attachment's pose) is model data the kinematics use.
        for k in self._snapshot_fields:
            getattr(self, k)[...] = arrays[k]
        self.sim.restore({k[4:]: v for k, v in arrays.items() if k.startswith("sim.")})
        self.rng.bit_generator.state = meta["rng"]

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reset every environment; returns (state (N, S), goal (N, G))."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs))
        return self.observe()


def register_task(task: Task) -> Task:
    TASKS[task.name] = task
    return task


def get(name: str) -> Task:
    """The task called ``name``; an unknown name is a ValueError listing the known ones."""
    _load_builtin()
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    return TASKS[name]


def names(transfer: bool | None = None) -> list[str]:
    """Task names, sorted; only transfer tasks (True) or only pre-training tasks (False)."""
    _load_builtin()
    return sorted(n for n, t in TASKS.items() if transfer is None or t.transfer == transfer)


def make(name: str, character: str, num_envs: int, seed: int | None = None):
    """A batch env of task ``name`` for ``character``; a character the task is not defined for
    is a ValueError naming both."""
    task = get(name)
    if character not in task.characters:
        raise ValueError(f"task {name!r} is defined for {', '.join(task.characters)}, not the {character}")
    return task.make(character, num_envs, seed)


def _load_builtin() -> None:
    """The built-in tasks register themselves when their modules are imported."""
    from . import carry_env, direction_env, dribble_env, heading_env  # noqa: F401
