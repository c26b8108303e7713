"""The task registry: every task a policy can be trained on, by name. The trainer (pre-training and
transfer), evaluation, the CLI, the job service and the Gymnasium registration all look tasks
up here.

A task is an entry of ``TASKS``: its name, the characters it is defined for, its batch env
("module:Class", a ``base.BatchEnv``), whether it is a transfer task (a goal of its own over
frozen primitives) or a pre-training one, whether it takes reference clips, a one-line
description and its Gymnasium id. Entries name their env by string, so this module (and the
service's API process, which lists tasks) imports neither MuJoCo nor torch; ``make`` imports
the env's module. Adding a task is its env's module plus one ``register_task`` line below.

Every env class takes the keywords ``character``, ``num_envs``, ``seed``, ``config`` (its
dataclass, ``Config``; None: the task's default), ``backend`` and ``device`` (the physics,
``physics.BACKENDS``), and ``clips`` where the task takes them.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass


def load(reference: str):
    """The object a "module:name" reference names (importing the module)."""
    module, _, name = reference.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Task:
    """name; characters it is defined for; env: "module:Class" of its batch env; transfer:
    whether it is a transfer task; description: one line for --help and the service's listing;
    gym_id: its Gymnasium id; config: "module:NAME" of its default config where that is not
    ``env.Config()``; clips: whether it imitates reference clips (then required); starts: where
    its training episodes may start ("default": as the task defines; "reference": reference
    states of the primitive set's corpus, ``TransferConfig.start``)."""

    name: str
    characters: tuple[str, ...]
    env: str
    transfer: bool
    description: str
    gym_id: str
    config: str | None = None
    clips: bool = False
    starts: tuple[str, ...] = ("default",)

    def env_class(self) -> type:
        return load(self.env)

    def default_config(self):
        return load(self.config) if self.config else self.env_class().Config()

    def make(self, character: str, num_envs: int, seed: int | None = None, *, clips=None, config=None,
             backend: str = "native", device: str = "cpu"):
        """A batch env of this task for ``character``; a character it is not defined for, clips
        it does not take or missing clips it needs are ValueErrors saying so."""
        if character not in self.characters:
            raise ValueError(f"task {self.name!r} is defined for {', '.join(self.characters)}, not the {character}")
        kwargs = {}
        if self.clips:
            if not clips:
                raise ValueError(f"task {self.name!r} (the {character}'s) needs reference clips (--clips)")
            kwargs["clips"] = list(clips)
        elif clips:
            raise ValueError(f"task {self.name!r} takes no clips (the {character} has no motion data to imitate)")
        return self.env_class()(character=character, num_envs=num_envs, seed=seed,
                                config=config if config is not None else self.default_config(),
                                backend=backend, device=device, **kwargs)


TASKS: dict[str, Task] = {}


def register_task(task: Task) -> Task:
    TASKS[task.name] = task
    return task


def get(name: str) -> Task:
    """The task called ``name``; an unknown name is a ValueError listing the known ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    return TASKS[name]


def names(transfer: bool | None = None) -> list[str]:
    """Task names, sorted; only transfer tasks (True) or only pre-training tasks (False)."""
    return sorted(n for n, t in TASKS.items() if transfer is None or t.transfer == transfer)


def make(name: str, character: str, num_envs: int, seed: int | None = None, *, clips=None, config=None,
         backend: str = "native", device: str = "cpu"):
    """A batch env of task ``name`` for ``character`` (``Task.make``)."""
    return get(name).make(character, num_envs, seed, clips=clips, config=config, backend=backend, device=device)


def characters() -> list[str]:
    """Every character some task is defined for, in the registry's order."""
    return list(dict.fromkeys(c for t in TASKS.values() for c in t.characters))


def pretraining_task(character: str) -> str:
    """The name of the pre-training task defined for ``character`` (imitation; direction for the
    Ant, which has no motion data)."""
    found = [t.name for t in TASKS.values() if not t.transfer and character in t.characters]
    if len(found) != 1:
        raise ValueError(f"no single pre-training task for the {character} (found: {', '.join(found) or 'none'})")
    return found[0]


# --- the tasks ---------------------------------------------------------------------------------

register_task(Task("imitation", ("humanoid", "biped", "trex"), "imitation.envs.imitation_env:ImitationEnv",
                   transfer=False, clips=True, gym_id="primo/Imitation-v0",
                   description="imitate reference clips (pre-training)"))
register_task(Task("direction", ("ant",), "imitation.envs.direction_env:DirectionEnv", transfer=False,
                   gym_id="primo/Direction-v0",
                   description="the Ant runs in a direction drawn from [0, 3 pi / 2] (pre-training)"))
register_task(Task("holdout", ("ant",), "imitation.envs.direction_env:DirectionEnv", transfer=True,
                   gym_id="primo/Holdout-v0", config="imitation.envs.direction_env:HOLDOUT",
                   description="the Ant runs in a held-out direction, from [3 pi / 2, 2 pi]"))
# The transfer tasks of characters with motion data may start in its reference states.
CORPUS_STARTS = ("default", "reference")
register_task(Task("heading", ("humanoid", "biped", "trex"), "imitation.envs.heading_env:HeadingEnv", transfer=True,
                   gym_id="primo/Heading-v0", starts=CORPUS_STARTS,
                   description="run at 1 m/s in a target heading that turns by up to 0.15 rad a step"))
register_task(Task("carry", ("humanoid", "biped"), "imitation.envs.carry_env:CarryEnv", transfer=True,
                   gym_id="primo/Carry-v0", starts=CORPUS_STARTS, description="carry a 5 kg box from a source table to a target table"))
register_task(Task("dribble", ("humanoid", "biped", "trex"), "imitation.envs.dribble_env:DribbleEnv", transfer=True,
                   gym_id="primo/Dribble-v0", starts=CORPUS_STARTS, description="dribble a soccer ball to a target on the ground"))
